"""Rebinds SubD Affector modifiers in .blend files: the batch tool for pipelines.

    blender -b FILE.blend --python scripts/ptf_rebind.py -- [--objects GLOB] [--modifiers GLOB]
        [--output OUT.blend | --in-place] [--report REPORT.json] [--shard I/N]
    blender -b --factory-startup --python scripts/ptf_rebind.py -- --files A.blend B.blend ...
        [--output-dir DIR | --in-place] [--report REPORT.json] [--shard I/N]

`-- --help` lists the options. This file only talks to Blender; argument parsing, shards, name
matching, the report and the atomic save are ptframes_tools/batch.py (no bpy there).
"""
import os
import sys
import time
import traceback

import bpy


sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from ptframes_tools import batch  # noqa: E402  (the add-on Blender enables is this folder)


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


def rebind_open_file(path, args, shard):
    """Rebinds the open file's matching modifiers (objects cut to `shard`) and saves the file as
    batch.save_plan says. Returns the report records."""
    layers = view_layers()
    records = []
    for ob, mods in targets(args, shard):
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
                               error)
            say(batch.progress_line(rec))
            records.append(rec)
    name = os.path.basename(path)
    if not records:
        say("[rebind] %s: no matching SubD Affector modifiers" % name)
    dest, why_not = batch.save_plan(path, records, args)
    if dest is None:
        if why_not:
            say("[rebind] %s: %s" % (name, why_not))
        return records
    try:
        batch.atomic_save(dest, lambda tmp: bpy.ops.wm.save_as_mainfile(filepath=tmp, copy=True))
    except Exception as e:
        error = "saving %s failed: %s" % (dest, batch.operator_message(str(e)))
        rec = batch.record(path, None, None, error=error)
        say(batch.progress_line(rec))
        records.append(rec)
    else:
        say("[rebind] %s: saved %s" % (name, dest))
    return records


def main():
    """Runs the tool on the arguments after `--`; returns the exit status."""
    args = batch.parse_args(batch.script_argv(sys.argv), bpy.data.filepath)
    records = []
    if args.files:
        files = batch.unique_sorted_files(args.files)
        chosen = batch.select_shard(files, args.shard)
        if args.shard != batch.ALL:
            say("[rebind] shard %d/%d: %d of %d files"
                % (args.shard.index, args.shard.count, len(chosen), len(files)))
        for path in chosen:
            try:
                bpy.ops.wm.open_mainfile(filepath=path, load_ui=True)
            except RuntimeError as e:
                rec = batch.record(path, None, None, error=batch.operator_message(str(e)))
                say(batch.progress_line(rec))
                records.append(rec)
                continue
            records += rebind_open_file(path, args, batch.ALL)
    else:
        records = rebind_open_file(bpy.data.filepath, args, args.shard)
    if not records:
        say("[rebind] nothing matched --objects %r --modifiers %r"
            % (args.objects, args.modifiers))
    if not batch.saves(args):
        say("[rebind] dry run: nothing saved (save with --output, --output-dir or --in-place)")
    status = batch.exit_status(records)
    if args.report:
        try:
            say("[rebind] report: %s" % batch.write_report(args.report, records))
        except OSError as e:
            say("[rebind] could not write the report: %s" % e)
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
