"""Where Blender's Python API differs between the Blenders ptframes builds (3.4.1, 4.3.2): the one
place the tools and tests ask. Everything else in bpy they use is the same in both.

- Edge creases: Blender 3.x has `MeshEdge.crease`; 4.0 removed it for the float attribute
  `crease_edge` on the edge domain (created on first use). Vertex creases: the `vertex_creases`
  layer in 3.x, the `crease_vert` attribute in 4.x (read by crease_values).
- A key for a data-block that survives renaming it: `ID.session_uid` where Blender has it (4.x),
  the data-block's address in 3.4 (which has no session_uid).
"""
import bpy

#: Blender's (major, minor), e.g. (3, 4) or (4, 3).
VERSION = tuple(bpy.app.version[:2])


def id_key(idblock):
    """A key for `idblock` that stays the same when it is renamed, within one session."""
    uid = getattr(idblock, "session_uid", None)
    return ("uid", uid) if uid is not None else ("address", idblock.as_pointer())


#: Whether creases are generic attributes (4.0 and later).
CREASES_ARE_ATTRIBUTES = VERSION >= (4, 0)


def _crease_attribute(mesh, create):
    attr = mesh.attributes.get("crease_edge")
    if attr is None and create:
        attr = mesh.attributes.new("crease_edge", 'FLOAT', 'EDGE')
    return attr


def edge_crease(mesh, edge_index):
    """The crease in [0, 1] of edge `edge_index` of `mesh` (0 where there is none)."""
    if not CREASES_ARE_ATTRIBUTES:
        return mesh.edges[edge_index].crease
    attr = _crease_attribute(mesh, create=False)
    return attr.data[edge_index].value if attr is not None else 0.0


def set_edge_crease(mesh, edge_index, value):
    """Sets the crease in [0, 1] of edge `edge_index` of `mesh`."""
    if not CREASES_ARE_ATTRIBUTES:
        mesh.edges[edge_index].crease = value
    else:
        _crease_attribute(mesh, create=True).data[edge_index].value = value


def crease_values(mesh):
    """(edge creases, vertex creases) of `mesh`: lists of floats in [0, 1], one per edge and one
    per vertex (zeros where the mesh has no crease layer). Blender 3.x keeps vertex creases in the
    `vertex_creases` layer, 4.x in the `crease_vert` attribute."""
    edges, verts = [0.0] * len(mesh.edges), [0.0] * len(mesh.vertices)
    if not CREASES_ARE_ATTRIBUTES:
        mesh.edges.foreach_get("crease", edges)
        if len(mesh.vertex_creases):
            mesh.vertex_creases[0].data.foreach_get("value", verts)
        return edges, verts
    for name, values in (("crease_edge", edges), ("crease_vert", verts)):
        attr = mesh.attributes.get(name)
        if attr is not None:
            attr.data.foreach_get("value", values)
    return edges, verts
