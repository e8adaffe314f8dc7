"""Rebinds SubD Affector modifiers in .blend files: the batch tool for pipelines.

    blender -b FILE.blend --python scripts/ptf_rebind.py -- [--objects GLOB] [--modifiers GLOB]
        [--output OUT.blend | --in-place] [--report REPORT.json] [--shard I/N]
    blender -b --factory-startup --python scripts/ptf_rebind.py -- --files A.blend B.blend ...
        [--output-dir DIR | --in-place] [--report REPORT.json] [--shard I/N]
    either form also: [--skip-unchanged PREVIOUS.json [--force]] [--timings TIMINGS.json]

`-- --help` lists the options. This file only talks to Blender; argument parsing, shards, name
matching, the report, the binding-state digest and the atomic save are ptframes_tools/batch.py
(no bpy there); here is what reads the open file.
"""
import array
import os
import sys
import time
import traceback

# When Blender handed over to this script: start-up (and the add-on) came before, so the farm
# (scripts/ptf_farm.py) measures its per-task overhead from this.
STARTED = time.time()

import bpy  # noqa: E402


sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ptframes_tools import batch, bpy_compat  # noqa: E402  (the add-on Blender enables is this folder)


def say(text):
    """Prints a progress line at once (the console may be a pipe)."""
    print(text, flush=True)


def layer_objects(layer_collection):
    """Pointers of the objects a view layer evaluates below `layer_collection` (excluded
    collections left out)."""
    if layer_collection.exclude:
        return set()
    found = {ob.as_pointer() for ob in layer_collection.collection.objects}
    for child in layer_collection.children:
        found |= layer_objects(child)
    return found


def view_layers():
    """(scene, view layer, pointers of the objects it evaluates) for every view layer of the open
    file, the current one first."""
    current = (bpy.context.scene, bpy.context.view_layer)
    pairs = [current] + [(scene, view_layer) for scene in bpy.data.scenes
                         for view_layer in scene.view_layers
                         if (scene, view_layer) != current]
    return [(scene, view_layer, layer_objects(view_layer.layer_collection))
            for scene, view_layer in pairs]


def evaluation_context(ob, layers):
    """Context members for the bind operator and the depsgraph of a view layer that evaluates
    `ob` (see view_layers), None when none does."""
    for scene, view_layer, pointers in layers:
        if ob.as_pointer() in pointers:
            return {"scene": scene, "view_layer": view_layer, "object": ob, "active_object": ob}
    return None


def update(context):
    """Evaluates the context's depsgraph (the modifier binds, unbinds and sets `error` during
    evaluation) and returns it."""
    with bpy.context.temp_override(**context):
        depsgraph = bpy.context.evaluated_depsgraph_get()
        depsgraph.update()
    return depsgraph


def press(mod, context):
    """Presses the modifier's Bind/Unbind button once and evaluates; returns the operator's
    error ("" when none)."""
    try:
        with bpy.context.temp_override(**context):
            bpy.ops.object.subd_affector_bind(modifier=mod.name)
    except RuntimeError as e:
        return batch.operator_message(str(e))
    finally:
        update(context)
    return ""


def set_bound(mod, bound, context):
    """Presses Bind/Unbind (the button toggles is_bound; a bind that cannot happen ends the
    request and says why); returns why `mod.is_bound` is not `bound`, "" when it is."""
    error = press(mod, context)
    if mod.is_bound == bound:
        return ""
    if bound:
        return mod.error or error or "still unbound after pressing Bind, and the modifier says nothing"
    return "could not unbind: %s" % (error or mod.error or "still bound after pressing Unbind")


def rebind(ob, mod, context):
    """Unbinds `mod` of `ob` when bound and binds it again; returns (vertices bound, error) with
    error "" on success."""
    error = set_bound(mod, False, context) if mod.is_bound else ""
    if not error:
        error = set_bound(mod, True, context)
    if not error:
        # Bound, yet the panel may show a problem (evaluated right after the bind).
        error = mod.error
    return (0 if error else mod.bound_vertex_count), error


def packed(collection, attribute, count, typecode):
    """`attribute` of every item of a bpy collection as packed machine values (bytes)."""
    values = array.array(typecode, [0]) * count
    collection.foreach_get(attribute, values)
    return values.tobytes()


def mesh_parts(label, mesh, creases):
    """State parts of a mesh: vertex positions and face topology, with `creases` also its edges
    and their creases and the vertex creases (what the affector's limit surface depends on)."""
    parts = [(label + ".positions", packed(mesh.vertices, "co", 3 * len(mesh.vertices), "f")),
             (label + ".face_sizes", packed(mesh.polygons, "loop_total", len(mesh.polygons), "i")),
             (label + ".face_vertices", packed(mesh.loops, "vertex_index", len(mesh.loops), "i"))]
    if creases:
        edge_creases, vertex_creases = bpy_compat.crease_values(mesh)
        parts += [(label + ".edges", packed(mesh.edges, "vertices", 2 * len(mesh.edges), "i")),
                  (label + ".edge_creases", array.array("f", edge_creases).tobytes()),
                  (label + ".vertex_creases", array.array("f", vertex_creases).tobytes())]
    return parts


def json_value(value):
    """An RNA property value as JSON can hold it: IDs by name, vectors and flag sets as lists;
    other structs by their type alone (their pointers change from run to run)."""
    if isinstance(value, bpy.types.ID):
        return value.name_full
    if isinstance(value, set):
        return sorted(value)
    if isinstance(value, (bool, int, float, str)) or value is None:
        return value
    if hasattr(value, "bl_rna"):
        return "<%s>" % value.bl_rna.identifier
    return [json_value(v) for v in value]


def modifier_settings(mod):
    """The settings of a modifier: its own editable properties (not the ones every modifier has,
    such as its name or visibility, nor read-only ones such as the results of a bind)."""
    common = {prop.identifier for prop in bpy.types.Modifier.bl_rna.properties}
    return {prop.identifier: json_value(getattr(mod, prop.identifier))
            for prop in mod.bl_rna.properties
            if prop.identifier not in common and not prop.is_readonly}


def shape_key_parts(label, mesh):
    """State parts of a mesh's shape keys (a skin's input is its key mix, not its vertices):
    every key's settings and positions."""
    keys = mesh.shape_keys
    if keys is None:
        return []
    parts = [(label + ".keys", [[k.name, k.value, k.mute, k.relative_key.name, k.vertex_group,
                                 k.interpolation] for k in keys.key_blocks]
              + [keys.use_relative])]
    for k in keys.key_blocks:
        parts.append((label + ".key." + k.name, packed(k.data, "co", 3 * len(k.data), "f")))
    return parts


def matrix(m):
    return [list(row) for row in m]


def binding_state(ob, mod, depsgraph):
    """The digest of what binding `mod` of `ob` depends on (batch.state_digest): the modifier's
    settings, the modifiers before it and theirs, the skin's rest mesh and shape keys, both
    objects' transforms and the affector's evaluated mesh with its creases, as the bind reads
    them. Not in it: what drives the modifiers before it (an armature's pose, say): --force."""
    before = []
    for other in ob.modifiers:
        if other.name == mod.name:
            break
        before.append([other.type, other.name, other.show_viewport, modifier_settings(other)])
    parts = [("settings", modifier_settings(mod)), ("stack", before),
             ("skin.type", ob.type), ("skin.matrix", matrix(ob.matrix_world))]
    if ob.type == 'MESH':
        parts += mesh_parts("skin", ob.data, creases=False) + shape_key_parts("skin", ob.data)
    affector = mod.affector
    if affector is not None:
        parts += [("affector.type", affector.type),
                  ("affector.matrix", matrix(affector.matrix_world))]
        if affector.type == 'MESH':
            parts += mesh_parts("affector", affector.evaluated_get(depsgraph).data, creases=True)
    return batch.state_digest(parts)


def binding_states(found, layers):
    """{(object name, modifier name): binding state} of the targets `found` (None for an object
    no view layer evaluates: it cannot be compared, nor rebound)."""
    states = {}
    for ob, mods in found:
        context = evaluation_context(ob, layers)
        depsgraph = update(context) if context is not None else None
        for mod in mods:
            states[(ob.name, mod.name)] = (binding_state(ob, mod, depsgraph)
                                           if depsgraph is not None else None)
    return states


def targets(args, shard):
    """(object, [SubD Affector modifiers]) of the open file's local objects matching --objects
    with modifiers matching --modifiers, sorted by object name, then cut to `shard`. Linked
    objects are left out (with a note): they are rebound in their own file."""
    found = []
    for ob in sorted(bpy.data.objects, key=lambda o: o.name_full):
        if not batch.matches(ob.name, args.objects):
            continue
        mods = [m for m in ob.modifiers
                if m.type == 'SUBD_AFFECTOR' and batch.matches(m.name, args.modifiers)]
        if not mods:
            continue
        if ob.library is not None:
            say("[rebind] skipping %s: linked from %s (rebind it there)"
                % (ob.name_full, ob.library.filepath))
            continue
        found.append((ob, mods))
    return batch.select_shard(found, shard)


def rebind_open_file(path, args, shard, previous):
    """Rebinds the open file's matching modifiers (objects cut to `shard`) and saves the file as
    batch.save_plan says; with --skip-unchanged leaves it alone when `previous` (see
    batch.read_previous_states) holds the same binding state for every one of them. Returns the
    report records and the seconds spent saving."""
    layers = view_layers()
    found = targets(args, shard)
    states = binding_states(found, layers) if args.skip_unchanged else {}
    earlier = batch.unchanged(path, states, previous, batch.output_path(path, args))
    if earlier is not None:
        records = [batch.skipped_record(path, rec, rec["state"]) for rec in earlier]
        for rec in records:
            say(batch.progress_line(rec))
        return records, 0.0
    records = []
    for ob, mods in found:
        context = evaluation_context(ob, layers)
        for mod in mods:
            start = time.perf_counter()
            if context is None:
                vertices, error = 0, ("the object is in no view layer (or only in excluded "
                                      "collections), so Blender does not evaluate it")
            else:
                try:
                    vertices, error = rebind(ob, mod, context)
                except Exception as e:  # an unexpected failure stays this modifier's
                    vertices, error = 0, "%s: %s" % (type(e).__name__, e)
            rec = batch.record(path, ob.name, mod.name, vertices, time.perf_counter() - start,
                               error, states.get((ob.name, mod.name)))
            say(batch.progress_line(rec))
            records.append(rec)
    name = os.path.basename(path)
    if not records:
        say("[rebind] %s: no matching SubD Affector modifiers" % name)
    dest, why_not = batch.save_plan(path, records, args)
    if dest is None:
        if why_not:
            say("[rebind] %s: %s" % (name, why_not))
        return records, 0.0
    start = time.perf_counter()
    try:
        batch.atomic_save(dest, lambda tmp: bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True))
    except Exception as e:
        error = "saving %s failed: %s" % (dest, batch.operator_message(str(e)))
        rec = batch.record(path, None, None, error=error)
        say(batch.progress_line(rec))
        records.append(rec)
    else:
        say("[rebind] %s: saved %s" % (name, dest))
    return records, time.perf_counter() - start


class Progress:
    """The records and per-file timings so far, written to --report and --timings as files
    finish (at most once a second, and at the end), so that an interrupted run leaves the
    records of what it finished."""

    def __init__(self, args):
        self.args = args
        self.records = []
        self.files = []
        self.written = 0.0

    def add(self, path, records, open_seconds, work_seconds, save_seconds):
        self.records += records
        self.files.append({"file": path, "open_seconds": open_seconds,
                           "work_seconds": round(work_seconds, 4),
                           "save_seconds": round(save_seconds, 4),
                           "skipped": bool(records) and len(batch.skipped(records)) == len(records)})
        if time.time() - self.written >= 1.0:
            self.write(final=False)

    def write(self, final):
        """Writes the report and the timings; returns False when the report could not be
        written (a failure of the run when final)."""
        self.written = time.time()
        if self.args.timings:
            try:
                batch.write_json(self.args.timings, {
                    "started": STARTED, "ended": time.time() if final else None,
                    "blender": bpy.app.version_string, "files": self.files})
            except OSError as e:
                say("[rebind] could not write the timings: %s" % e)
        if not self.args.report:
            return True
        try:
            path = batch.write_report(self.args.report, self.records)
        except OSError as e:
            say("[rebind] could not write the report: %s" % e)
            return False
        if final:
            say("[rebind] report: %s" % path)
        return True


def main():
    """Runs the tool on the arguments after `--`; returns the exit status."""
    args = batch.parse_args(batch.script_argv(sys.argv), bpy.data.filepath)
    previous = {}
    if args.skip_unchanged and not args.force:
        try:
            previous = batch.read_previous_states(args.skip_unchanged)
        except ValueError as e:  # rebinding too much is safe, skipping wrongly is not
            say("[rebind] %s: nothing is skipped" % e)
    progress = Progress(args)
    if args.files:
        files = batch.unique_sorted_files(args.files)
        chosen = batch.select_shard(files, args.shard)
        if args.shard != batch.ALL:
            say("[rebind] shard %d/%d: %d of %d files"
                % (args.shard.index, args.shard.count, len(chosen), len(files)))
        for path in chosen:
            start = time.perf_counter()
            try:
                bpy.ops.wm.open_mainfile(filepath=path, load_ui=True)
            except RuntimeError as e:
                rec = batch.record(path, None, None, error=batch.operator_message(str(e)))
                say(batch.progress_line(rec))
                progress.add(path, [rec], round(time.perf_counter() - start, 4), 0.0, 0.0)
                continue
            opened = time.perf_counter()
            records, save_seconds = rebind_open_file(path, args, batch.ALL, previous)
            work_seconds = time.perf_counter() - opened - save_seconds
            progress.add(path, records, round(opened - start, 4), work_seconds, save_seconds)
    else:
        start = time.perf_counter()
        records, save_seconds = rebind_open_file(bpy.data.filepath, args, args.shard, previous)
        # Blender opened the file before this script ran: its load time is in the start-up.
        progress.add(bpy.data.filepath, records, None,
                     time.perf_counter() - start - save_seconds, save_seconds)
    records = progress.records
    if not records:
        say("[rebind] nothing matched --objects %r --modifiers %r"
            % (args.objects, args.modifiers))
    if not batch.saves(args):
        say("[rebind] dry run: nothing saved (save with --output, --output-dir or --in-place)")
    status = batch.exit_status(records)
    if not progress.write(final=True):
        status = 1
    say("[rebind] " + batch.summary(records))
    return status


if __name__ == "__main__":
    try:
        status = main()
    except Exception:  # Blender would exit with status 0 after an uncaught exception
        traceback.print_exc()
        status = 1
    sys.exit(status)
