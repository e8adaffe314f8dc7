"""Blender's own limit surface against ptframes' on OpenSubdiv's regression shapes.

Issue 13 reported the SubD Affector's LIMIT skin 1e-3 to 7e-3 of the diagonal off Blender's
Subdivision Surface (limit surface on, quality 10) on the catmark_val2_* and
catmark_nonman_quadpole* shapes. Here each shape is imported with Blender's OBJ importer, given
its tags as Blender has them (creases; interpolateboundary as Boundary Smooth), subdivided by
Blender with the limit surface on at quality 10, and the subdivided vertices are bound by `ptf`:
`ptf info` reports how far they lie from ptframes' limit surface. Run with PTF_CLI (the `ptf`
binary) set, as ctest does.
"""
import json
import os
import subprocess
import sys

import bpy

sys.path.insert(0, os.path.dirname(__file__))
import ptf_testing as T  # noqa: E402
from ptframes_tools import bpy_compat, osd_shapes  # noqa: E402

# Same surface, same library: ptframes' limit points against Blender's within 1e-5 of the diagonal.
TOL = 1e-5


def shape_tags(obj_text):
    """(creases [(a, b, sharpness)], interpolateboundary rule) of an OBJ's `t` lines."""
    creases, boundary = [], 2
    for line in obj_text.splitlines():
        t = line.split()
        if len(t) < 3 or t[0] != "t":
            continue
        ints = int(t[2].split("/")[0])
        if t[1] == "crease":
            idx = [int(x) for x in t[3:3 + ints]]
            s = float(t[3 + ints])
            creases += [(idx[k], idx[k + 1], s) for k in range(0, ints, 2)]
        elif t[1] == "interpolateboundary":
            boundary = int(t[3])
    return creases, boundary


def blender_limit_distance(name, folder, boundary_override=None):
    """Max distance (over the diagonal) of Blender's level-2 limit vertices from ptframes' surface."""
    T.reset()
    obj_path = os.path.join(folder, name + ".obj")
    osd_shapes.convert(os.path.join(osd_shapes.DEFAULT_SHAPES_DIR, name + ".h"), obj_path)
    bpy.ops.wm.obj_import(filepath=obj_path, forward_axis='Y', up_axis='Z')
    ob = bpy.context.selected_objects[0]
    me = ob.data
    with open(obj_path) as f:
        creases, boundary = shape_tags(f.read())
    edges = {tuple(sorted(e.vertices)): e.index for e in me.edges}
    for a, b, s in creases:  # sharpness = 10 c^2
        bpy_compat.set_edge_crease(me, edges[tuple(sorted((a, b)))], min(1.0, (s / 10.0) ** 0.5))
    mod = ob.modifiers.new("Subdivision", 'SUBSURF')
    mod.levels = 2
    mod.quality = 10
    mod.use_limit_surface = True
    mod.use_creases = True
    rule = boundary if boundary_override is None else boundary_override
    mod.boundary_smooth = 'PRESERVE_CORNERS' if rule == 1 else 'ALL'
    points = os.path.join(folder, name + "_blender_limit.obj")
    with open(points, "w") as f:
        for v in T.evaluated(ob):
            f.write("v %.9g %.9g %.9g\n" % tuple(v))
    affector = obj_path
    with open(obj_path) as f:
        lines = f.read().splitlines()
    if len(me.polygons) != sum(1 for line in lines if line.startswith("f ")):
        # Blender 4 drops a face with the vertices of another (catmark_val2_nonman's back-to-back
        # pairs): the mesh Blender subdivides is then another cage, so ptframes binds that one.
        # Vertices keep their indices, so the crease tags still apply; hole tags would not.
        assert not any(line.startswith("t hole") for line in lines), name
        print("%s: Blender holds %d of the file's faces" % (name, len(me.polygons)))
        affector = os.path.join(folder, name + "_as_blender_holds_it.obj")
        with open(affector, "w") as f:
            f.writelines("v %.9g %.9g %.9g\n" % tuple(v.co) for v in me.vertices)
            f.writelines("f %s\n" % " ".join(str(i + 1) for i in p.vertices) for p in me.polygons)
            f.writelines(line + "\n" for line in lines if line.startswith("t "))
    bind = os.path.join(folder, name + ".ptfb")
    cli = os.environ["PTF_CLI"]
    args = [cli, "bind", "--affector", affector, "--mesh", points, "--frame-type", "limit", "--quiet",
            "-o", bind]
    if boundary_override is not None:
        args[4:4] = ["--boundary", {1: "edge-and-corner", 2: "edge-only"}[boundary_override]]
    subprocess.run(args, check=True)
    info = json.loads(subprocess.run([cli, "info", bind], check=True, capture_output=True,
                                     text=True).stdout)
    return info["distance_to_limit"]["max_over_diagonal"], len(me.polygons)


def original_vertex_limits(name, folder):
    """Blender's limit points of the cage's own vertices (the first vertices of its Subdivision
    Surface result) and the cage's vertex positions, after blender_limit_distance(name, ...)."""
    ob = bpy.context.selected_objects[0]
    n = len(ob.data.vertices)
    return T.evaluated(ob)[:n], [v.co.copy() for v in ob.data.vertices]


class BlenderLimitSurface(T.unittest.TestCase):
    """Where Blender's mesh holds the shape as OpenSubdiv does and Blender adds no rule of its own,
    its limit surface is ptframes'; where it differs, the test shows Blender's reason."""

    def setUp(self):
        self.folder = T.temp_dir()

    def test_same_limit_surface_as_blender(self):
        for name in ("catmark_cube", "catmark_torus", "catmark_val2_nonman", "catmark_edgecorner",
                     "catmark_car"):
            d, _ = blender_limit_distance(name, self.folder)
            print("%-28s Blender's limit vertices off ptframes' limit surface: %.1e" % (name, d))
            self.assertLess(d, TOL, name)

    def test_valence_two_vertex_between_sharp_edges_is_a_corner_in_blender(self):
        # Blender marks a vertex with exactly two edges as a corner as sharp as the softer edge
        # (intern/opensubdiv/internal/topology/topology_refiner_factory.cc: "If its vertex where 2
        # non-manifold edges meet adjust vertex sharpness to the edges"); OpenSubdiv keeps such a
        # vertex on a smooth crease. catmark_val2_interior's vertex 30 ends two infinitely sharp
        # creases: Blender's limit point there is the vertex itself (a corner), OpenSubdiv's is not.
        d, _ = blender_limit_distance("catmark_val2_interior", self.folder)
        self.assertGreater(d, 1e-3)
        limits, cage = original_vertex_limits("catmark_val2_interior", self.folder)
        diag = T.bbox_diagonal(cage)
        self.assertLess((limits[30] - cage[30]).length, TOL * diag)
        print("catmark_val2_interior: %.1e off; Blender holds vertex 30 as a corner" % d)

    def test_faces_with_a_repeated_vertex_do_not_survive_blenders_import(self):
        # catmark_nonman_quadpole*: quads that repeat their pole vertex. Blender's mesh cannot hold
        # such a face, so its OBJ importer rewrites them: its surface is of another mesh.
        for name in ("catmark_nonman_quadpole8", "catmark_nonman_quadpole64"):
            d, _ = blender_limit_distance(name, self.folder)
            ob = bpy.context.selected_objects[0]
            with open(os.path.join(self.folder, name + ".obj")) as f:
                listed = [[int(t.split("/")[0]) - 1 for t in line.split()[1:]]
                          for line in f if line.startswith("f ")]
            held = [list(p.vertices) for p in ob.data.polygons]
            self.assertTrue(any(len(set(f)) < len(f) for f in listed), name)
            self.assertNotEqual(listed, held, name)
            print("%s: %.1e off; Blender's mesh rewrote %d of %d faces" %
                  (name, d, sum(a != b for a, b in zip(listed, held)), len(listed)))


if __name__ == "__main__":
    T.run([BlenderLimitSurface])
