"""Side-by-side benchmark in the patched Blender: SubD Affector vs Surface Deform.

    build/blender/bin/blender -b --factory-startup --python scripts/ptf_benchmark_blender.py -- \\
        [--sizes 10000 40000 100000 1000000] [--cages body uvsphere suzanne regular irregular ...] \\
        [--faces 1000 10000] [--frames 8] [--runs 1] [--out build/benchmark] [--shared-affector N] \\
        [--export-cages DIR]

Builds the same scenes for every contender in one process — an affector cage and a skin near its
limit surface — and times, per contender:
  - bind: the bind operator, wall time;
  - deform: one depsgraph update with the affector moving, modifier on minus modifier off, best of
    --frames frames (on and off alternating); for the SubD Affector also its own evaluation_time and
    core_time of that frame, whose difference is the modifier's glue over the core (affector mesh,
    vertex groups, checks);
  - deform in a rig: the same with an Armature modifier first on the skin and its bone turned a
    little every frame in both states (a rig playing back), so that the skin is evaluated in both
    and on minus off is the modifier's cost alone (best of 2 × --frames). The bone is posed rather
    than the skin tagged from Python: a tag from outside the depsgraph makes it copy the skin's
    object every frame, modifiers and their bind data included (Surface Deform's: 40k small
    allocations, 35 ms per frame at 40k skin vertices), and Surface Deform then read its binding
    from that cold copy, 4 times slower than in playback.
Cages, real-shaped first:
  - "body": a quad-dominant torso tube, 716 quads, 84 extraordinary vertices of valence 3 and 5,
    three open boundaries (scripts/ptframes_tools/cages.py);
  - "uvsphere": Blender's UV sphere, 64 segments x 32 rings (two valence-64 poles of triangles);
  - "suzanne": Blender's monkey (triangles, poles, open boundaries at the eyes);
  - "catmark_car", "catmark_pawn" (or any catmark_* name): OpenSubdiv's regression shapes, creases
    included (from the shapes scripts/install_deps.sh fetches);
  their skin: N vertices sampled from the cage's own Subdivision Surface (limit surface, at the
  first level with at least N vertices), each moved outward along its normal by 0.1 to 1 % of
  the cage's size (a character's skin is its subdivided cage, sculpted);
  - "regular", "irregular": the limits — a quad torus of ~1k or ~10k faces (--faces), or the same
    with every quad split in two and creases on a ring; their skin a dense torus shell.
Contenders: SubD Affector (POLY, LIMIT, POLY_TRANSLATION), Surface Deform bound to the cage, and
Surface Deform bound to the cage with a level-2 Subdivision Surface modifier on it (what Blender
riggers do today to follow a smooth affector), and a floor: the bound SubD Affector at strength 0,
which does no per-vertex work, so it measures what Blender's evaluation of any deform modifier costs
on the skin. Prints a table with ratios against Surface Deform,
writes OUT/benchmark.json, OUT/benchmark.md (the table) and, when matplotlib is available,
OUT/benchmark.png (ns per vertex vs vertex count, log-log).
"""
import argparse
import json
import math
import os
import sys
import time

import bpy
from ptframes_tools import bpy_compat, frame_types  # the add-on the build installs and enables


def parse_args():
    argv = sys.argv[sys.argv.index("--") + 1:] if "--" in sys.argv else []
    ap = argparse.ArgumentParser(prog="ptf_benchmark_blender.py")
    ap.add_argument("--sizes", type=int, nargs="+", default=[10000, 40000, 100000, 1000000])
    ap.add_argument("--cages", nargs="+", default=["body", "uvsphere", "suzanne", "regular", "irregular"])
    ap.add_argument("--faces", type=int, nargs="+", default=[1000, 10000])
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--runs", type=int, default=1,
                    help="repeat every case this many times: each contender's fastest bind and its median frame "
                         "and rig times over the runs")
    ap.add_argument("--out", default=os.path.join(os.getcwd(), "build", "benchmark"))
    ap.add_argument("--shared-affector", type=int, default=0, metavar="N",
                    help="instead, per scene bind N meshes one after the other to one affector and time "
                         "each bind (later binds share the affector's limit surface): OUT/benchmark_shared.md")
    ap.add_argument("--export-cages", metavar="DIR",
                    help="write the real-shaped cages as OBJ files into DIR (for the core benchmark's "
                         "PTF_BENCHMARK_CAGES) and stop")
    ap.add_argument("--report-only", metavar="JSON",
                    help="re-render the table, summary and plot from an earlier benchmark.json")
    return ap.parse_args(argv)


def torus_cage(name, n, irregular):
    R, r = 2.0, 0.7
    verts = [((R + r * math.cos(2 * math.pi * j / n)) * math.cos(2 * math.pi * i / n),
              (R + r * math.cos(2 * math.pi * j / n)) * math.sin(2 * math.pi * i / n),
              r * math.sin(2 * math.pi * j / n)) for j in range(n) for i in range(n)]
    faces = []
    for j in range(n):
        for i in range(n):
            q = (j * n + i, j * n + (i + 1) % n, ((j + 1) % n) * n + (i + 1) % n, ((j + 1) % n) * n + i)
            faces += [(q[0], q[1], q[2]), (q[0], q[2], q[3])] if irregular else [q]
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    if irregular:  # a creased ring
        for e in me.edges:
            a, b = e.vertices
            if a // n == 0 and b // n == 0:
                bpy_compat.set_edge_crease(me, e.index, 0.8)
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


TORI = ("regular", "irregular")


def mesh_object(name, verts, faces, creases=()):
    """A mesh object from vertices, faces and (edge, crease) pairs, linked to the scene."""
    me = bpy.data.meshes.new(name)
    me.from_pydata(verts, [], faces)
    if creases:
        lookup = {tuple(sorted(e.vertices)): e for e in me.edges}
        for (a, b), c in creases:
            bpy_compat.set_edge_crease(me, lookup[tuple(sorted((a, b)))].index, c)
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def real_cage(kind, name="cage"):
    """One of the real-shaped cages (see the module doc), as a mesh object at the origin."""
    if kind == "body":
        from ptframes_tools import cages
        return mesh_object(name, *cages.body_cage())
    if kind in ("uvsphere", "suzanne"):
        if kind == "uvsphere":
            bpy.ops.mesh.primitive_uv_sphere_add(segments=64, ring_count=32)
        else:
            bpy.ops.mesh.primitive_monkey_add()
        ob = bpy.context.active_object
        ob.name = ob.data.name = name
        return ob
    if kind.startswith("catmark_"):
        from ptframes_tools import osd_shapes
        path = os.path.join(osd_shapes.DEFAULT_SHAPES_DIR, kind + ".h")
        with open(path) as f:
            text = osd_shapes.shape_obj_text(f.read())
        verts, faces, creases = [], [], []
        for line in text.splitlines():
            w = line.split()
            if not w:
                continue
            if w[0] == "v":
                verts.append(tuple(float(x) for x in w[1:4]))
            elif w[0] == "f":
                faces.append(tuple(int(x.split("/")[0]) - 1 for x in w[1:]))
            elif w[:2] == ["t", "crease"]:
                # Blender's crease c is OpenSubdiv sharpness c * c * 10.
                ints = [int(x) for x in w[3:3 + int(w[2].split("/")[1])]]
                sharp = float(w[-1])
                c = min(1.0, math.sqrt(max(sharp, 0.0) / 10.0))
                creases += [((ints[k], ints[k + 1]), c) for k in range(len(ints) - 1)]
        return mesh_object(name, verts, faces, creases)
    raise ValueError("unknown cage %r" % kind)


def surface_skin(name, cage, count, seed=1):
    """`count` vertices sampled from the cage's Subdivision Surface (limit surface, the first level
    with at least `count` vertices), each moved outward along its normal by 0.1 to 1 % of the
    cage's size."""
    import numpy as np
    ob = bpy.data.objects.new(name + "_subdivided", cage.data)
    bpy.context.scene.collection.objects.link(ob)
    level = 1
    while len(cage.data.polygons) * 4 ** level < count and level < 8:
        level += 1
    sub = ob.modifiers.new("subsurf", 'SUBSURF')
    sub.levels = sub.render_levels = level
    sub.use_limit_surface = True
    me = ob.evaluated_get(update()).data
    n = len(me.vertices)
    co = np.empty(3 * n, np.float32)
    me.vertices.foreach_get("co", co)
    normals = np.empty(3 * n, np.float32)
    me.vertices.foreach_get("normal", normals)
    co, normals = co.reshape(-1, 3), normals.reshape(-1, 3)
    rng = np.random.default_rng(seed)
    pick = np.sort(rng.choice(n, size=min(count, n), replace=False))
    size = float(np.linalg.norm(co.max(axis=0) - co.min(axis=0)))
    offset = rng.uniform(0.001, 0.01, size=(len(pick), 1)).astype(np.float32) * size
    points = co[pick] + offset * normals[pick]
    bpy.data.objects.remove(ob)
    skin_me = bpy.data.meshes.new(name)
    skin_me.vertices.add(len(points))
    skin_me.vertices.foreach_set("co", points.ravel())
    skin_me.update()
    skin = bpy.data.objects.new(name, skin_me)
    bpy.context.scene.collection.objects.link(skin)
    return skin


def export_cages(out_dir, kinds):
    """Writes the real-shaped cages as OBJ files (what the core benchmark reads)."""
    os.makedirs(out_dir, exist_ok=True)
    for kind in kinds:
        if kind in TORI:
            continue
        bpy.ops.wm.read_factory_settings(use_empty=True)
        ob = real_cage(kind)
        me = ob.data
        lines = ["v %.9g %.9g %.9g" % tuple(v.co) for v in me.vertices]
        lines += ["f " + " ".join(str(i + 1) for i in p.vertices) for p in me.polygons]
        creases = [(e, bpy_compat.edge_crease(me, e.index)) for e in me.edges]
        lines += ["t crease 2/1/0 %d %d %.6g" % (e.vertices[0], e.vertices[1], 10.0 * c ** 2)
                  for e, c in creases if c > 0]
        path = os.path.join(out_dir, kind + ".obj")
        with open(path + ".tmp", "w") as f:
            f.write("\n".join(lines) + "\n")
        os.replace(path + ".tmp", path)
        print("[bench] wrote %s (%d faces)" % (path, len(me.polygons)))


def torus_skin(name, count):
    side = int(math.ceil(math.sqrt(count)))
    R, r = 2.0, 0.66
    verts = [((R + r * math.cos(2 * math.pi * (k // side) / side)) * math.cos(2 * math.pi * (k % side) / side),
              (R + r * math.cos(2 * math.pi * (k // side) / side)) * math.sin(2 * math.pi * (k % side) / side),
              r * math.sin(2 * math.pi * (k // side) / side)) for k in range(count)]
    me = bpy.data.meshes.new(name)
    me.vertices.add(count)
    me.vertices.foreach_set("co", [c for v in verts for c in v])
    me.update()
    ob = bpy.data.objects.new(name, me)
    bpy.context.scene.collection.objects.link(ob)
    return ob


def update():
    dg = bpy.context.evaluated_depsgraph_get()
    dg.update()
    return dg


def pose(cage, frame):
    """Moves the affector's vertices (a travelling wave) and tags it."""
    co = [0.0] * (3 * len(cage.data.vertices))
    cage.data.vertices.foreach_get("co", co)
    for i in range(0, len(co), 3):
        co[i + 2] += 0.02 * math.sin(co[i] * 3.0 + frame)
    cage.data.vertices.foreach_set("co", co)
    cage.data.update()


def timed_bind(skin, mod):
    op = bpy.ops.object.subd_affector_bind if mod.type == 'SUBD_AFFECTOR' else bpy.ops.object.surfacedeform_bind
    t0 = time.perf_counter()
    with bpy.context.temp_override(object=skin, active_object=skin):
        op(modifier=mod.name)
    update()
    return time.perf_counter() - t0


def armature():
    """An armature with one bone: the skin's rig in the rigged measurement."""
    arm = bpy.data.armatures.new("rig")
    ob = bpy.data.objects.new("rig", arm)
    bpy.context.scene.collection.objects.link(ob)
    bpy.context.view_layer.objects.active = ob
    bpy.ops.object.mode_set(mode='EDIT')
    bone = arm.edit_bones.new("bone")
    bone.head, bone.tail = (0, 0, 0), (0, 0, 1)
    bpy.ops.object.mode_set(mode='OBJECT')
    return ob


def skin_displacement(skin):
    """Largest distance between the skin's evaluated and input positions."""
    import numpy as np
    dg = update()
    evaluated = skin.evaluated_get(dg).data.vertices
    a = np.empty(3 * len(evaluated), np.float32)
    evaluated.foreach_get("co", a)
    b = np.empty(3 * len(skin.data.vertices), np.float32)
    skin.data.vertices.foreach_get("co", b)
    return float(np.abs(a - b).max()) if a.shape == b.shape else math.inf


def frame_time(skin, cage, mod, frames, rigged=False):
    """Best per-frame depsgraph update with the modifier on, minus the same with it off; and for
    the SubD Affector, its own timings of that best frame (evaluation_time, core_time: seconds).
    rigged: the skin has an Armature modifier first whose bone turns a little every frame in both
    states, as in a rig playing back, so the difference is the modifier's cost alone (otherwise,
    turning the modifier off also spares Blender's evaluation of the skin: coordinate copies,
    bounds, normals)."""
    arm = skin.modifiers.get("rig")
    if rigged and arm is None:
        arm = skin.modifiers.new("rig", 'ARMATURE')
        arm.object = armature()
        arm.object.pose.bones["bone"].rotation_mode = 'XYZ'
        with bpy.context.temp_override(object=skin, active_object=skin):
            bpy.ops.object.modifier_move_to_index(modifier="rig", index=0)
    if arm is not None:
        arm.show_viewport = rigged

    # On and off alternate frame by frame (host noise drifts), each timed update preceded by an
    # untimed one after the toggle (which rebuilds the depsgraph relations).
    best = {True: (math.inf, None, None), False: (math.inf, None, None)}
    for f in range(frames):
        for show in (True, False):
            mod.show_viewport = show
            update()
            pose(cage, f)
            if rigged:
                # The armature's pose changes (the depsgraph re-evaluates the skin through its
                # relation, as in playback; the skin needs no weights to the bone for that).
                arm.object.pose.bones["bone"].rotation_euler[2] = 0.001 * (f % 7 + 1) * (1 if show else -1)
            t0 = time.perf_counter()
            dg = update()
            skin.evaluated_get(dg).data.vertices[0].co  # make sure the skin was evaluated
            own = (mod.evaluation_time * 1e-3, mod.core_time * 1e-3) if mod.type == 'SUBD_AFFECTOR' else (None, None)
            best[show] = min(best[show], (time.perf_counter() - t0,) + own, key=lambda x: x[0])
    mod.show_viewport = True
    on, off = best[True], best[False]
    return max(on[0] - off[0], 0.0), on[1], on[2]


# The bound modifier at strength 0 (the identity, no per-vertex work): what Blender's evaluation of
# a deform modifier costs on this skin (coordinate copies, bounds, normals) plus the modifier's
# glue (cage conversion, checks). Any deform modifier pays at least this.
FLOOR = "Floor: SubD Affector, strength 0"


def run_case(cage_kind, faces, size, frames):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    n = max(4, int(round(math.sqrt(faces / (2 if cage_kind == "irregular" else 1)))))
    results = []
    contenders = [("SubD Affector " + ft, 'SUBD_AFFECTOR', ft, False) for ft in frame_types.FRAME_TYPES]
    contenders += [("Surface Deform", 'SURFACE_DEFORM', None, False),
                   ("Surface Deform + Subsurf 2", 'SURFACE_DEFORM', None, True),
                   (FLOOR, 'SUBD_AFFECTOR', 'POLY_TRANSLATION', False)]
    for label, kind, frame_type, subsurf in contenders:
        bpy.ops.wm.read_factory_settings(use_empty=True)
        if cage_kind in TORI:
            cage = torus_cage("cage", n, cage_kind == "irregular")
            skin = torus_skin("skin", size)
        else:
            cage = real_cage(cage_kind)
            skin = surface_skin("skin", cage, size)
        if subsurf:
            cage.modifiers.new("subsurf", 'SUBSURF').levels = 2
        mod = skin.modifiers.new(label, kind)
        if kind == 'SUBD_AFFECTOR':
            mod.affector = cage
            mod.frame_type = frame_type
        else:
            mod.target = cage
        bind = timed_bind(skin, mod)
        bound = mod.is_bound
        if label == FLOOR:
            mod.strength = 0.0
        deform, modifier, core = frame_time(skin, cage, mod, frames) if bound else (float("nan"), None, None)
        # A bound modifier that leaves the skin where it was did no work worth timing (Surface
        # Deform can fail after binding without saying so through Python): no figure for it.
        effect = skin_displacement(skin) if bound else 0.0
        working = bound and (effect > 0.0 or label == FLOOR)
        if not working:
            deform = float("nan")
        # Twice the frames: both states carry the skin's whole evaluation, so the difference is a
        # small one between two larger, noisier times.
        rig = frame_time(skin, cage, mod, 2 * frames, rigged=True)[0] if working else float("nan")
        results.append({"contender": label, "cage": cage_kind, "cage_faces": len(cage.data.polygons),
                        "vertices": size, "bind_s": bind, "deform_s": deform, "deform_rig_s": rig,
                        "bound": bound, "moved_skin": working, "modifier_s": modifier, "core_s": core,
                        "error": getattr(mod, "error", "")})
        print("[bench] %-28s %-9s %6d faces %8d verts: bind %8.3f s  deform %8.2f ms  in a rig %8.2f ms  %s"
              % (label, cage_kind, len(cage.data.polygons), size, bind, deform * 1e3, rig * 1e3,
                 "" if working else "NOT BOUND" if not bound else "DID NOT MOVE THE SKIN"), flush=True)
    return results


def shared_affector(cage_kind, faces, size, count):
    """Bind times of `count` SubD Affector meshes bound one after the other to one affector."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    n = max(4, int(round(math.sqrt(faces / (2 if cage_kind == "irregular" else 1)))))
    cage = torus_cage("cage", n, cage_kind == "irregular") if cage_kind in TORI else real_cage(cage_kind)
    times = []
    for k in range(count):
        skin = torus_skin("skin%d" % k, size) if cage_kind in TORI else surface_skin("skin%d" % k, cage, size, k)
        mod = skin.modifiers.new("SubD Affector", 'SUBD_AFFECTOR')
        mod.affector = cage
        times.append(timed_bind(skin, mod))
        if not mod.is_bound:
            raise RuntimeError("bind failed: %s" % mod.error)
    print("[bench] shared affector %-9s %6d faces %8d verts: binds %s s" % (
        cage_kind, len(cage.data.polygons), size, " / ".join("%.3f" % t for t in times)), flush=True)
    return {"cage": cage_kind, "cage_faces": len(cage.data.polygons), "vertices": size, "bind_s": times}


def machine():
    """What the figures came from."""
    cpu = ""
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), "")
    except OSError:
        pass
    u = os.uname()
    return {"cpu": cpu, "cores": os.cpu_count(), "system": "%s %s" % (u.sysname, u.release),
            "blender": bpy.app.version_string, "threads": bpy.context.scene.render.threads}


def num(x, fmt="%.0f"):
    """A figure, or a dash where there is none (a contender that did not move the skin)."""
    return "–" if x != x else fmt % x


def glue_share(r):
    """The modifier's own share of its evaluation: everything but the core's time (affector mesh,
    vertex groups, checks), from the modifier's evaluation_time and core_time; None when unknown."""
    if not r or not r.get("modifier_s"):
        return None
    return max(r["modifier_s"] - r["core_s"], 0.0) / r["modifier_s"]


def summary(results, m, path):
    """One row per scene: SubD Affector's frame types against Surface Deform and the floor. Where
    Surface Deform refuses the cage (it binds nothing, or leaves the skin where it was), the ratios
    are taken against Surface Deform on the cage's Subdivision Surface instead, marked †."""
    def get(contender, scene):
        return next((r for r in results if r["contender"] == contender
                     and (r["cage"], r["cage_faces"], r["vertices"]) == scene), None)

    def works(r):
        return r is not None and r.get("moved_skin") and r["deform_s"] == r["deform_s"]

    scenes = list(dict.fromkeys((r["cage"], r["cage_faces"], r["vertices"]) for r in results))
    rows = ["| cage | faces | skin vertices | deform ns/vertex: SubD POLY / LIMIT / PT | Surface Deform "
            "| SD + Subsurf 2 | floor | SubD × SD | in a rig: SubD × SD | modifier glue "
            "| bind µs/vertex: SubD (worst type) | Surface Deform | SubD × SD |",
            "|---|---:|---:|---|---:|---:|---:|---|---|---:|---:|---:|---|"]
    refused = False
    for scene in scenes:
        subd = [get("SubD Affector " + ft, scene) for ft in ("POLY", "LIMIT", "POLY_TRANSLATION")]
        sd, sub, floor = get("Surface Deform", scene), get("Surface Deform + Subsurf 2", scene), get(FLOOR, scene)
        if None in subd or sd is None:
            continue
        ref, mark = (sd, "") if works(sd) else ((sub, "†") if works(sub) else (None, ""))
        refused |= not works(sd)

        def ns(r):
            return r["deform_s"] / r["vertices"] * 1e9 if works(r) else float("nan")

        def us(r):
            return r["bind_s"] / r["vertices"] * 1e6

        def span(v, mark=mark):
            return "%.1f–%.1f×%s" % (min(v), max(v), mark) if v else "–"

        ratios = [ref["deform_s"] / r["deform_s"] for r in subd if ref and r["deform_s"] > 0]
        worst_bind = max(subd, key=lambda r: r["bind_s"])
        glue = [glue_share(r) for r in subd if glue_share(r) is not None]
        rig = [ref["deform_rig_s"] / r["deform_rig_s"] for r in subd
               if ref and r.get("deform_rig_s", 0) > 0 and ref.get("deform_rig_s", 0) > 0]
        rows.append("| %s | %d | %d | %s | %s | %s | %s | %s | %s | %s | %.2f | %s | %s |" % (
            scene[0], scene[1], scene[2], " / ".join(num(ns(r)) for r in subd),
            num(ns(sd)) if works(sd) else "refused", num(ns(sub)) if works(sub) else "refused",
            num(ns(floor)), span(ratios), span(rig),
            "%.1f %%" % (100 * max(glue)) if glue else "–",
            us(worst_bind), "%.2f%s" % (us(ref), mark) if ref else "–",
            "%.1f×%s" % (ref["bind_s"] / worst_bind["bind_s"], mark) if ref else "–"))
    rows += [""]
    if refused:
        rows += ["† Surface Deform refused the bare cage (\"Target contains concave polygons\" / \"invalid "
                 "polygons\" on the console): against Surface Deform on the cage's level-2 Subdivision "
                 "Surface instead.", ""]
    rows += ["%s, %d cores, %s, Blender %s, %d threads."
             % (m["cpu"], m["cores"], m["system"], m["blender"], m["threads"])]
    with open(path, "w") as f:
        f.write("\n".join(rows) + "\n")


def report(results, out):
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "benchmark.json"), "w") as f:
        json.dump({"machine": machine(), "results": results}, f, indent=1)
    lines = []
    print("\n%-34s %-9s %6s %8s %10s %12s %8s %9s"
          % ("contender", "cage", "faces", "verts", "bind us/v", "deform ns/v", "bind x", "deform x"))
    lines.append("| contender | cage | faces | skin vertices | bind µs/vertex | deform ns/vertex | bind × SD "
                 "| deform × SD | in a rig ns/vertex | in a rig × SD | modifier ms (core ms) |")
    lines.append("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for r in results:
        sd = next(x for x in results if x["contender"] == "Surface Deform" and x["cage"] == r["cage"]
                  and x["cage_faces"] == r["cage_faces"] and x["vertices"] == r["vertices"])
        row = (r["contender"], r["cage"], r["cage_faces"], r["vertices"], r["bind_s"] / r["vertices"] * 1e6,
               r["deform_s"] / r["vertices"] * 1e9, sd["bind_s"] / r["bind_s"],
               sd["deform_s"] / r["deform_s"] if r["deform_s"] > 0 else float("nan"))
        print("%-34s %-9s %6d %8d %10.2f %12.1f %8.1f %9.1f" % row)
        own = ("%.2f (%.2f)" % (r["modifier_s"] * 1e3, r["core_s"] * 1e3)) if r.get("modifier_s") else "–"
        rig, sd_rig = r.get("deform_rig_s", float("nan")), sd.get("deform_rig_s", float("nan"))
        lines.append("| %s | %s | %d | %d | %.2f | %s | %.1f | %s | %s | %s | %s |" % (
            row[:5] + (num(row[5], "%.1f"), row[6], num(row[7], "%.1f"), num(rig / r["vertices"] * 1e9, "%.1f"),
                       "%.1f" % (sd_rig / rig) if rig > 0 else "–", own)))
    m = machine()
    lines.append("")
    lines.append("%s, %d cores, %s, Blender %s, %d threads."
                 % (m["cpu"], m["cores"], m["system"], m["blender"], m["threads"]))
    with open(os.path.join(out, "benchmark.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    summary(results, m, os.path.join(out, "benchmark_summary.md"))
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        print("[bench] matplotlib not available: no plot")
        return
    configs = sorted({(r["cage"], r["cage_faces"]) for r in results})
    cols = min(2, len(configs))
    rows_n = (len(configs) + cols - 1) // cols
    fig, axes = plt.subplots(rows_n, cols, figsize=(6 * cols, 4.2 * rows_n), squeeze=False)
    for ax, (cage, faces) in zip(axes.flat, configs):
        for contender in dict.fromkeys(r["contender"] for r in results):
            # Log axes: no 0 or NaN.
            rows = sorted((r for r in results
                           if (r["contender"], r["cage"], r["cage_faces"]) == (contender, cage, faces)
                           and r["deform_s"] > 0), key=lambda r: r["vertices"])
            if rows:
                ax.plot([r["vertices"] for r in rows], [r["deform_s"] / r["vertices"] * 1e9 for r in rows],
                        marker="o", label=contender, linestyle=":" if contender == FLOOR else "-")
        ax.set_title("%s cage, %d faces" % (cage, faces), fontsize=9)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("skin vertices")
        ax.set_ylabel("deform ns per vertex per frame")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6)
    for ax in list(axes.flat)[len(configs):]:
        ax.axis("off")
    m = machine()
    fig.suptitle("Per-frame deform in Blender %s, %s, %d cores" % (m["blender"], m["cpu"], m["cores"]), fontsize=9)
    fig.savefig(os.path.join(out, "benchmark.png"), dpi=120, bbox_inches="tight")
    print("[bench] plot: %s" % os.path.join(out, "benchmark.png"))


def main():
    args = parse_args()
    if args.report_only:
        with open(args.report_only) as f:
            report(json.load(f)["results"], args.out)
        return
    if args.export_cages:
        export_cages(args.export_cages, args.cages)
        return
    if args.shared_affector:
        rows = [shared_affector(c, f, n, args.shared_affector)
                for c in args.cages for f in (args.faces if c in TORI else [0]) for n in args.sizes]
        os.makedirs(args.out, exist_ok=True)
        m = machine()
        with open(os.path.join(args.out, "benchmark_shared.json"), "w") as f:
            json.dump({"machine": m, "results": rows}, f, indent=1)
        lines = ["| cage | faces | skin vertices | bind s: 1st / 2nd / … mesh on the affector |",
                 "|---|---:|---:|---|"]
        lines += ["| %s | %d | %d | %s |"
                  % (r["cage"], r["cage_faces"], r["vertices"], " / ".join("%.2f" % t for t in r["bind_s"]))
                  for r in rows]
        lines += ["", "%s, %d cores, %s, Blender %s, %d threads."
                  % (m["cpu"], m["cores"], m["system"], m["blender"], m["threads"])]
        with open(os.path.join(args.out, "benchmark_shared.md"), "w") as f:
            f.write("\n".join(lines) + "\n")
        return
    runs = []
    for run in range(max(1, args.runs)):
        rows = []
        for cage_kind in args.cages:
            for faces in (args.faces if cage_kind in TORI else [0]):
                for size in args.sizes:
                    rows += run_case(cage_kind, faces, size, args.frames)
        runs.append(rows)
    report(over_runs(runs), args.out)


def over_runs(runs):
    """One row per contender and case from several runs: the fastest bind of those that bound (a
    wall time: the host's noise only adds to it), the median frame and rig times of those that
    worked (differences of two timings: noise goes either way), and the modifier's own timings
    of the run whose frame time is that median."""
    def median(values):
        values = sorted(v for v in values if v is not None and not math.isnan(v))
        return values[len(values) // 2] if values else float("nan")
    merged = []
    for rows in zip(*runs):
        bound = [r for r in rows if r["bound"]]
        m = dict(rows[0])
        m["bound"] = bool(bound)
        m["moved_skin"] = any(r["moved_skin"] for r in rows)
        m["bind_s"] = min(r["bind_s"] for r in (bound or rows))
        m["deform_s"] = median(r["deform_s"] for r in rows)
        m["deform_rig_s"] = median(r["deform_rig_s"] for r in rows)
        at_median = [r for r in rows if r["deform_s"] == m["deform_s"]]
        if at_median:
            m["modifier_s"], m["core_s"], m["error"] = (at_median[0]["modifier_s"], at_median[0]["core_s"],
                                                        at_median[0]["error"])
        merged.append(m)
    return merged


if __name__ == "__main__":
    main()
