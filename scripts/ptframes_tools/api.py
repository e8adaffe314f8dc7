"""Python API for laying out frame types on a SubD Affector modifier's vertex groups.

Every verb works without the UI (pipeline scripts) and is what the add-on's operators call:

    from ptframes_tools import api
    api.setup_groups(skin, "SubD Affector")                       # create and hook the groups
    api.set_frame_type(skin, "SubD Affector", 'POLY_TRANSLATION', vertices=[0, 1, 2])
    api.set_frame_type(skin, "SubD Affector", 'POLY', vertex_group="brow")
    api.smooth_transition(skin, "SubD Affector", iterations=4)
    api.update_preview(skin, "SubD Affector")                     # colour attribute by frame type
    t, r = api.frame_weights(skin, "SubD Affector")
"""
import bpy

from . import bpy_compat, frame_types

PREVIEW_ATTRIBUTE = "PTF Frame Types"


def modifier_frame_types():
    """The modifier's frame types as its RNA enum defines them, in the panel's order:
    a tuple of (identifier, name, description), ready for an EnumProperty's items."""
    prop = bpy.types.SubdAffectorModifier.bl_rna.properties['frame_type']
    return tuple((item.identifier, item.name, item.description) for item in prop.enum_items)


def has_affector_modifier(obj):
    """Whether obj is a mesh with at least one SubD Affector modifier."""
    return obj is not None and obj.type == 'MESH' and any(
        m.type == 'SUBD_AFFECTOR' for m in obj.modifiers)


def affector_modifier(obj, modifier=None):
    """The named SubD Affector modifier of obj, or its first one; raises ValueError if none."""
    mods = [m for m in obj.modifiers if m.type == 'SUBD_AFFECTOR']
    if modifier is not None:
        mods = [m for m in mods if m.name == modifier]
    if not mods:
        raise ValueError("%s has no SubD Affector modifier%s"
                         % (obj.name, "" if modifier is None else " named %r" % modifier))
    return mods[0]


def setup_groups(obj, modifier=None):
    """Creates the translation and rotation vertex groups if missing (named after the modifier)
    and hooks them to it. Vertices not yet painted take the modifier's frame type, so the
    deformation does not change. Returns (translation_group, rotation_group)."""
    mod = affector_modifier(obj, modifier)
    t0, r0 = frame_types.weights_of(mod.frame_type)
    made = []
    for prop, suffix, default in (("translation_vertex_group", "translation", t0),
                                  ("rotation_vertex_group", "rotation", r0)):
        name = getattr(mod, prop) or "%s %s" % (mod.name, suffix)
        group = obj.vertex_groups.get(name)
        if group is None:
            group = obj.vertex_groups.new(name=name)
            group.add(range(len(obj.data.vertices)), default, 'REPLACE')
        setattr(mod, prop, group.name)
        made.append(group)
    return tuple(made)


def _group_weights(obj, group):
    """Per-vertex weights of a vertex group (0 outside it)."""
    w = [0.0] * len(obj.data.vertices)
    gi = group.index
    for v in obj.data.vertices:
        for g in v.groups:
            if g.group == gi:
                w[v.index] = g.weight
                break
    return w


def _set_group_weights(obj, group, weights, vertices=None):
    """Writes weights (a full per-vertex list) for the given vertices (None: all)."""
    indices = range(len(weights)) if vertices is None else vertices
    by_value = {}
    for i in indices:
        by_value.setdefault(round(weights[i], 6), []).append(i)
    for value, idx in by_value.items():
        group.add(idx, value, 'REPLACE')


def frame_weights(obj, modifier=None):
    """(t, r): per-vertex translation and rotation weights as the modifier will use them
    (vertex groups where set, inverted on request, otherwise the modifier's frame type)."""
    mod = affector_modifier(obj, modifier)
    n = len(obj.data.vertices)
    out = []
    for prop, invert, index in (("translation_vertex_group", "invert_translation_vertex_group", 0),
                                ("rotation_vertex_group", "invert_rotation_vertex_group", 1)):
        group = obj.vertex_groups.get(getattr(mod, prop))
        if group is None:
            out.append([frame_types.weights_of(mod.frame_type)[index]] * n)
            continue
        w = _group_weights(obj, group)
        out.append([1.0 - x for x in w] if getattr(mod, invert) else w)
    return out[0], out[1]


def vertices_of(obj, vertices=None, vertex_group=None, selected=False):
    """Vertex indices from an explicit list, a vertex group (weight > 0) or the selection."""
    if vertices is not None:
        return sorted(set(int(i) for i in vertices))
    if vertex_group is not None:
        group = obj.vertex_groups.get(vertex_group)
        if group is None:
            raise ValueError("%s has no vertex group %r" % (obj.name, vertex_group))
        w = _group_weights(obj, group)
        return [i for i, x in enumerate(w) if x > 0.0]
    if selected:
        return [v.index for v in obj.data.vertices if v.select]
    return list(range(len(obj.data.vertices)))


def set_frame_type(obj, modifier, frame_type, vertices=None, vertex_group=None, selected=False,
                   amount=1.0):
    """Lays a frame type on vertices (a list, a vertex group, the selection, or all), blending
    their weights toward the type's by `amount` (1: replace). Returns the vertices changed."""
    mod = affector_modifier(obj, modifier)
    t_target, r_target = frame_types.weights_of(frame_type)
    tg, rg = setup_groups(obj, mod.name)
    # Write the values the modifier will read: inverted groups store 1 - w.
    t, r = frame_weights(obj, mod.name)
    idx = vertices_of(obj, vertices, vertex_group, selected)
    for i in idx:
        t[i] = frame_types.blend_towards(t[i], t_target, amount)
        r[i] = frame_types.blend_towards(r[i], r_target, amount)
    _store(obj, mod, tg, rg, t, r, idx)
    return idx


def _store(obj, mod, tg, rg, t, r, idx):
    ts = [1.0 - x for x in t] if mod.invert_translation_vertex_group else t
    rs = [1.0 - x for x in r] if mod.invert_rotation_vertex_group else r
    _set_group_weights(obj, tg, ts, idx)
    _set_group_weights(obj, rg, rs, idx)
    obj.data.update()


def edge_neighbours(mesh):
    ring = [[] for _ in mesh.vertices]
    for e in mesh.edges:
        a, b = e.vertices
        ring[a].append(b)
        ring[b].append(a)
    return ring


def smooth_transition(obj, modifier=None, iterations=4, factor=0.5, vertices=None,
                      vertex_group=None, selected=False):
    """Smooths the translation and rotation weights across edges so that regions of different
    frame types blend instead of meeting at a seam. Limited to the given vertices (default all)."""
    mod = affector_modifier(obj, modifier)
    tg, rg = setup_groups(obj, mod.name)
    t, r = frame_weights(obj, mod.name)
    movable = set(vertices_of(obj, vertices, vertex_group, selected))
    ring = edge_neighbours(obj.data)
    t = frame_types.smooth(t, ring, iterations, factor, movable)
    r = frame_types.smooth(r, ring, iterations, factor, movable)
    _store(obj, mod, tg, rg, t, r, sorted(movable))


def update_preview(obj, modifier=None):
    """Colours the mesh by frame type in a colour attribute (LIMIT blue, POLY_TRANSLATION green,
    POLY red, blends in between) and makes it the active colour. Show it with Solid shading and
    colour 'Attribute'. Returns the attribute."""
    t, r = frame_weights(obj, modifier)
    mesh = obj.data
    attr = mesh.color_attributes.get(PREVIEW_ATTRIBUTE)
    if attr is None:
        attr = mesh.color_attributes.new(PREVIEW_ATTRIBUTE, 'FLOAT_COLOR', 'POINT')
    colors = []
    for ti, ri in zip(t, r):
        colors.extend(frame_types.preview_color(ti, ri))
    attr.data.foreach_set("color", colors)
    mesh.color_attributes.active_color = attr
    mesh.update()
    return attr


# --- Painting a frame type with a brush -----------------------------------------------------------
#
# Blender paints one vertex group at a time, a frame type is two weights. A paint session paints a
# scratch group with weight 1; after every stroke the scratch weight s of each vertex (the brush's
# accumulated strength there) blends both groups from their values at the session's start toward the
# frame type: t = lerp(t0, t_type, s), r = lerp(r0, r_type, s).

STROKE_GROUP = "PTF paint stroke"
# bpy_compat.id_key(object) -> (modifier name, frame type, t0, r0): keyed so that renaming the
# object keeps its session.
_sessions = {}


def begin_paint(obj, modifier, frame_type):
    """Starts (or switches) a paint session: the scratch group becomes the active group and the
    brush weight 1, so strokes paint `frame_type`."""
    mod = affector_modifier(obj, modifier)
    frame_types.weights_of(frame_type)
    finish_paint(obj)
    setup_groups(obj, mod.name)
    t0, r0 = frame_weights(obj, mod.name)
    group = obj.vertex_groups.get(STROKE_GROUP) or obj.vertex_groups.new(name=STROKE_GROUP)
    group.add(range(len(obj.data.vertices)), 0.0, 'REPLACE')
    obj.vertex_groups.active_index = group.index
    _sessions[bpy_compat.id_key(obj)] = (mod.name, frame_type, t0, r0)
    settings = bpy.context.scene.tool_settings
    settings.unified_paint_settings.weight = 1.0
    if settings.weight_paint and settings.weight_paint.brush:
        settings.weight_paint.brush.weight = 1.0
    return group


def painting(obj):
    """The frame type being painted on obj, or None."""
    session = _sessions.get(bpy_compat.id_key(obj))
    return session[1] if session else None


def apply_stroke(obj):
    """Folds the scratch group's weights into the translation and rotation groups. Returns True if
    anything changed (called after every stroke by the add-on's depsgraph handler)."""
    session = _sessions.get(bpy_compat.id_key(obj))
    group = obj.vertex_groups.get(STROKE_GROUP)
    if session is None or group is None:
        return False
    mod_name, frame_type, t0, r0 = session
    mods = [m for m in obj.modifiers if m.type == 'SUBD_AFFECTOR' and m.name == mod_name]
    tg = obj.vertex_groups.get(mods[0].translation_vertex_group) if mods else None
    rg = obj.vertex_groups.get(mods[0].rotation_vertex_group) if mods else None
    if tg is None or rg is None or len(t0) != len(obj.data.vertices):
        # The modifier, its groups or the mesh changed under the session: nothing to paint into.
        del _sessions[bpy_compat.id_key(obj)]
        return False
    mod = mods[0]
    t_target, r_target = frame_types.weights_of(frame_type)
    s = _group_weights(obj, group)
    t_now, r_now = frame_weights(obj, mod_name)
    changed = []
    for i, si in enumerate(s):
        t = frame_types.blend_towards(t0[i], t_target, si)
        r = frame_types.blend_towards(r0[i], r_target, si)
        if abs(t - t_now[i]) > 1e-6 or abs(r - r_now[i]) > 1e-6:
            t_now[i], r_now[i] = t, r
            changed.append(i)
    if changed:
        _store(obj, mod, tg, rg, t_now, r_now, changed)
    return bool(changed)


def finish_paint(obj):
    """Ends a paint session: applies the last stroke and removes the scratch group."""
    if bpy_compat.id_key(obj) in _sessions:
        apply_stroke(obj)
        _sessions.pop(bpy_compat.id_key(obj), None)
    group = obj.vertex_groups.get(STROKE_GROUP)
    if group is not None:
        obj.vertex_groups.remove(group)
