/* SPDX-License-Identifier: GPL-2.0-or-later */

/** \file
 * \ingroup modifiers
 *
 * SubD Affector: the mesh follows the Catmull-Clark limit surface of an affector cage, each
 * vertex taking its frame's rotation and translation from the limit surface or the cage
 * (DreamWorks TM 2013-001, "Poly Translation Frames"). Blender 4.3's layer: mesh access (positions
 * as a float3 attribute, OffsetIndices faces, corner_verts), creases as the crease_edge and
 * crease_vert attributes, the callbacks, the panel and file I/O; the bind/deform protocol shared
 * with every Blender is in subd_affector_common.inc (blender_modifier/common), every computation
 * is the core's. No exception leaves this file.
 */

#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <memory>
#include <new>
#include <optional>
#include <string>
#include <vector>

#include "BLI_math_base.h"
#include "BLI_math_matrix.h"
#include "BLI_math_vector.h"
#include "BLI_string.h"
#include "BLI_utildefines.h"

#include "BLT_translation.hh"

#include "DNA_defaults.h"
#include "DNA_mesh_types.h"
#include "DNA_meshdata_types.h"
#include "DNA_modifier_types.h"
#include "DNA_object_types.h"
#include "DNA_screen_types.h"

#include "BKE_customdata.hh"
#include "BKE_deform.hh"
#include "BKE_global.hh"
#include "BKE_lib_query.hh"
#include "BKE_mesh.hh"
#include "BKE_mesh_wrapper.hh"
#include "BKE_modifier.hh"
#include "BKE_object_types.hh"
#include "BKE_subdiv.hh"

#include "BLO_read_write.hh"

#include "UI_interface.hh"
#include "UI_resources.hh"

#include "RNA_access.hh"
#include "RNA_prototypes.hh"

#include "DEG_depsgraph.hh"
#include "DEG_depsgraph_build.hh"
#include "DEG_depsgraph_query.hh"

#include "MEM_guardedalloc.h"

#include "MOD_modifiertypes.hh"
#include "MOD_ui_common.hh"
#include "MOD_util.hh"

#include "ptframes/ptframes.h"

/** The last evaluation's timings of an original modifier, in milliseconds (0 before the first);
 * read by the RNA properties evaluation_time and core_time (rna_modifier.cc). */
extern "C" void MOD_subdaffector_timings(const ModifierData *md,
                                         float *r_evaluation_ms,
                                         float *r_core_ms);

namespace {

using blender::float3;
using blender::int2;
using blender::OffsetIndices;
using blender::Span;

/** The affector's cage: the mesh after its leading deform modifiers and shape keys, before any
 * generative modifier (a trailing Subdivision Surface shows the limit surface, it is not part of
 * the cage). Null when the affector has no evaluated mesh. An affector in edit mode evaluates to
 * a BMesh wrapper: its mesh arrays are filled first. */
const Mesh *affector_cage_mesh(Object *affector_eval)
{
  Mesh *mesh = affector_eval->runtime->mesh_deform_eval;
  if (mesh == nullptr) {
    mesh = BKE_modifier_get_evaluated_mesh_from_evaluated_object(affector_eval);
  }
  if (mesh != nullptr) {
    BKE_mesh_wrapper_ensure_mdata(mesh);
  }
  return mesh;
}

/** Affector space to skin space: the cage follows both objects' current transforms. */
void affector_to_skin(const Object *skin, const Object *affector, float r_mat[4][4])
{
  float world_to_skin[4][4];
  invert_m4_m4(world_to_skin, skin->object_to_world().ptr());
  mul_m4_m4m4(r_mat, world_to_skin, affector->object_to_world().ptr());
}

/** Vertex and face counts, as the shared part asks for them. */
int mesh_vertex_count(const Mesh *mesh)
{
  return mesh->verts_num;
}
int mesh_face_count(const Mesh *mesh)
{
  return mesh->faces_num;
}

/** Creases as Blender 4.x keeps them: float attributes, null where the mesh has none. */
const float *edge_creases(const Mesh *mesh)
{
  return static_cast<const float *>(
      CustomData_get_layer_named(&mesh->edge_data, CD_PROP_FLOAT, "crease_edge"));
}
const float *vertex_creases(const Mesh *mesh)
{
  return static_cast<const float *>(
      CustomData_get_layer_named(&mesh->vert_data, CD_PROP_FLOAT, "crease_vert"));
}

/** OpenSubdiv sharpness of a crease in [0, 1], as the Subdivision Surface modifier maps it.
 * Blender 4.x saves creases as floats, so a value survives save and reopen exactly; a file bound
 * in 3.4 held creases at 8-bit precision, which 4.x reads back as the same k / 255 that 3.4 bound
 * to. */
float crease_sharpness(const float crease)
{
  return blender::bke::subdiv::crease_to_sharpness(clamp_f(crease, 0.0f, 1.0f));
}

/** Whether `bound` is the sharpness of crease `crease`: as 4.x holds it, or as Blender 3.4 bound
 * it. A 3.4 build bound the 8-bit value its files keep (k / 255, truncated: see its layer), but
 * 3.4 also writes the float crease layer, which is what 4.x reads back from such a file; a binding
 * made in 3.4 must still hold on the unedited affector. */
bool is_bound_crease(const float bound, const float crease)
{
  const float c = clamp_f(crease, 0.0f, 1.0f);
  return bound == crease_sharpness(c) ||
         bound == crease_sharpness(float(int(c * 255.0f)) / 255.0f);
}

/** The cage topology (faces, creases as sharpness c*c*10) of an affector mesh. */
void cage_topology(const Mesh *mesh, ptf::CageTopology &topology)
{
  /* Cleared, not reallocated: every frame checks the affector's topology into the same buffers. */
  topology.vertex_count = mesh->verts_num;
  topology.face_sizes.clear();
  topology.face_vertices.clear();
  topology.edge_sharpness.clear();
  topology.vertex_sharpness.clear();
  const OffsetIndices faces = mesh->faces();
  const Span<int> corner_verts = mesh->corner_verts();
  topology.face_sizes.reserve(size_t(faces.size()));
  topology.face_vertices.reserve(size_t(corner_verts.size()));
  for (const int f : faces.index_range()) {
    topology.face_sizes.push_back(int(faces[f].size()));
    for (const int corner : faces[f]) {
      topology.face_vertices.push_back(corner_verts[corner]);
    }
  }
  if (const float *crease = edge_creases(mesh)) {
    const Span<int2> edges = mesh->edges();
    for (const int i : edges.index_range()) {
      if (crease[i] > 0.0f) {
        topology.edge_sharpness.push_back({edges[i][0], edges[i][1], crease_sharpness(crease[i])});
      }
    }
  }
  if (const float *crease = vertex_creases(mesh)) {
    for (int i = 0; i < mesh->verts_num; i++) {
      if (crease[i] > 0.0f) {
        topology.vertex_sharpness.push_back({i, crease_sharpness(crease[i])});
      }
    }
  }
}

/** Whether the affector mesh has exactly the bound topology (what cage_topology would build),
 * read in place: the per-frame check allocates and copies nothing. The faces are compared as
 * whole arrays (sizes from the offsets in one pass, corners with memcmp): face by face, with an
 * exit at each corner, it took 5.5 us per frame on the UV sphere's 2048 faces. */
bool same_topology(const Mesh *mesh, const ptf::CageTopology &bound)
{
  const Span<int> offsets = mesh->face_offsets();
  const Span<int> corner_verts = mesh->corner_verts();
  const int faces_num = mesh->faces_num;
  if (mesh->verts_num != bound.vertex_count || faces_num != bound.face_count() ||
      corner_verts.size() != int64_t(bound.face_vertices.size()))
  {
    return false;
  }
  bool sizes_differ = false;
  for (int f = 0; f < faces_num; f++) {
    sizes_differ |= offsets[f + 1] - offsets[f] != bound.face_sizes[size_t(f)];
  }
  if (sizes_differ ||
      (!corner_verts.is_empty() && std::memcmp(corner_verts.data(),
                                               bound.face_vertices.data(),
                                               size_t(corner_verts.size()) * sizeof(int)) != 0))
  {
    return false;
  }
  size_t next_edge = 0;
  if (const float *crease = edge_creases(mesh)) {
    const Span<int2> edges = mesh->edges();
    for (const int i : edges.index_range()) {
      if (crease[i] > 0.0f) {
        if (next_edge >= bound.edge_sharpness.size()) {
          return false;
        }
        const ptf::EdgeSharpness &was = bound.edge_sharpness[next_edge];
        if (was.v0 != edges[i][0] || was.v1 != edges[i][1] ||
            !is_bound_crease(was.sharpness, crease[i])) {
          return false;
        }
        next_edge++;
      }
    }
  }
  size_t next_vertex = 0;
  if (const float *crease = vertex_creases(mesh)) {
    for (int i = 0; i < mesh->verts_num; i++) {
      if (crease[i] > 0.0f) {
        if (next_vertex >= bound.vertex_sharpness.size()) {
          return false;
        }
        /* Vertex creases were floats in 3.4's files too: bound exactly. */
        const ptf::VertexSharpness now = {i, crease_sharpness(crease[i])};
        if (!(bound.vertex_sharpness[next_vertex] == now)) {
          return false;
        }
        next_vertex++;
      }
    }
  }
  /* The boundary rule is the modifier's (subd_affector_do checks it); the others are fixed. */
  return next_edge == bound.edge_sharpness.size() &&
         next_vertex == bound.vertex_sharpness.size() &&
         bound.crease_method == ptf::CreaseMethod::Normal &&
         bound.triangles == ptf::TriangleSubdivision::Catmark && bound.holes.empty();
}

/** Cage vertex positions in skin space: mul_v3_m4v3's arithmetic in a loop the compiler can
 * vectorize (a call per vertex took 9.6 us per frame on the UV sphere's 2050 vertices; with the
 * faces compared as arrays, the modifier's time outside the core went from 17-19 to 6-7 us). */
void cage_positions(const Mesh *mesh, const float mat[4][4], std::vector<float> &r_positions)
{
  const Span<float3> positions = mesh->vert_positions();
  r_positions.resize(size_t(positions.size()) * 3);
  const float3 *in = positions.data();
  float *out = r_positions.data();
  const int64_t n = positions.size();
  for (int64_t i = 0; i < n; i++) {
    const float x = in[i][0], y = in[i][1], z = in[i][2];
    for (int c = 0; c < 3; c++) {
      out[3 * i + c] = x * mat[0][c] + y * mat[1][c] + mat[2][c] * z + mat[3][c];
    }
  }
}

/** uiItemR's "no flags" in this Blender. */
constexpr auto kUiItemNone = UI_ITEM_NONE;

#include "subd_affector_common.inc"

}  // namespace

void MOD_subdaffector_timings(const ModifierData *md, float *r_evaluation_ms, float *r_core_ms)
{
  read_timings(md, r_evaluation_ms, r_core_ms);
}

static void update_depsgraph(ModifierData *md, const ModifierUpdateDepsgraphContext *ctx)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  if (smd->affector != nullptr) {
    /* Creases are generic attributes in 4.x: the evaluated affector carries them. */
    DEG_add_object_relation(
        ctx->node, smd->affector, DEG_OB_COMP_GEOMETRY, "SubD Affector Modifier");
    DEG_add_object_relation(
        ctx->node, smd->affector, DEG_OB_COMP_TRANSFORM, "SubD Affector Modifier");
  }
  DEG_add_depends_on_transform_relation(ctx->node, "SubD Affector Modifier");
}

static void deform_verts(ModifierData *md,
                         const ModifierEvalContext *ctx,
                         Mesh *mesh,
                         blender::MutableSpan<blender::float3> positions)
{
  const Clock::time_point start = Clock::now();
  timing_begin(md);
  subd_affector_do(
      md, ctx, mesh, reinterpret_cast<float(*)[3]>(positions.data()), int(positions.size()));
  timing_end(md, ctx, start);
}

static void panel_register(ARegionType *region_type)
{
  modifier_panel_register(region_type, eModifierType_SubdAffector, subd_affector_panel_draw);
}

static void blend_write(BlendWriter *writer, const ID * /*id_owner*/, const ModifierData *md)
{
  const SubdAffectorModifierData *smd = reinterpret_cast<const SubdAffectorModifierData *>(md);
  BLO_write_struct(writer, SubdAffectorModifierData, smd);
  if (smd->bind_data != nullptr) {
    /* One byte array: the core's versioned, checksummed format (validated when loaded). */
    BLO_write_uint8_array(
        writer, uint(smd->bind_data_size), static_cast<const uint8_t *>(smd->bind_data));
  }
}

static void blend_read(BlendDataReader *reader, ModifierData *md)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  if (smd->bind_data != nullptr && smd->bind_data_size > 0) {
    /* Files from the 3.4 build wrote the blob raw (BLO_write_raw): the same bytes. */
    BLO_read_uint8_array(
        reader, size_t(smd->bind_data_size), reinterpret_cast<uint8_t **>(&smd->bind_data));
  }
  else {
    smd->bind_data = nullptr;
  }
  if (smd->bind_data == nullptr) {
    smd->bind_data_size = 0;
  }
  smd->bind_id = new_bind_id(); /* Runtime caches of this session never match a read binding. */
}

ModifierTypeInfo modifierType_SubdAffector = {
    /*idname*/ "SubdAffector",
    /*name*/ N_("SubdAffector"),
    /*struct_name*/ "SubdAffectorModifierData",
    /*struct_size*/ sizeof(SubdAffectorModifierData),
    /*srna*/ &RNA_SubdAffectorModifier,
    /*type*/ ModifierTypeType::OnlyDeform,
    /*flags*/ eModifierTypeFlag_AcceptsMesh | eModifierTypeFlag_SupportsEditmode,
    /*icon*/ ICON_MOD_MESHDEFORM,

    /*copy_data*/ copy_data,

    /*deform_verts*/ deform_verts,
    /*deform_matrices*/ nullptr,
    /*deform_verts_EM*/ nullptr,
    /*deform_matrices_EM*/ nullptr,
    /*modify_mesh*/ nullptr,
    /*modify_geometry_set*/ nullptr,

    /*init_data*/ init_data,
    /*required_data_mask*/ required_data_mask,
    /*free_data*/ free_data,
    /*is_disabled*/ is_disabled,
    /*update_depsgraph*/ update_depsgraph,
    /*depends_on_time*/ nullptr,
    /*depends_on_normals*/ nullptr,
    /*foreach_ID_link*/ foreach_ID_link,
    /*foreach_tex_link*/ nullptr,
    /*free_runtime_data*/ free_runtime_data,
    /*panel_register*/ panel_register,
    /*blend_write*/ blend_write,
    /*blend_read*/ blend_read,
    /*foreach_cache*/ nullptr,
};
