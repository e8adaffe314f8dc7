/* SPDX-License-Identifier: GPL-2.0-or-later */

/** \file
 * \ingroup modifiers
 *
 * SubD Affector: the mesh follows the Catmull-Clark limit surface of an affector cage, each
 * vertex taking its frame's rotation and translation from the limit surface or the cage
 * (DreamWorks TM 2013-001, "Poly Translation Frames"). Blender 3.4's layer: mesh access, creases,
 * the callbacks, the panel and file I/O; the bind/deform protocol shared with every Blender is in
 * subd_affector_common.inc (blender_modifier/common), every computation is the core's. No
 * exception leaves this file.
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

#include "BLI_math.h"
#include "BLI_string.h"
#include "BLI_utildefines.h"

#include "BLT_translation.h"

#include "DNA_defaults.h"
#include "DNA_mesh_types.h"
#include "DNA_meshdata_types.h"
#include "DNA_modifier_types.h"
#include "DNA_object_types.h"
#include "DNA_screen_types.h"

#include "BKE_context.h"
#include "BKE_customdata.h"
#include "BKE_deform.h"
#include "BKE_global.h"
#include "BKE_lib_id.h"
#include "BKE_lib_query.h"
#include "BKE_mesh.h"
#include "BKE_mesh_wrapper.h"
#include "BKE_modifier.h"
#include "BKE_screen.h"
#include "BKE_subdiv.h"

#include "BLO_read_write.h"

#include "UI_interface.h"
#include "UI_resources.h"

#include "RNA_access.h"
#include "RNA_prototypes.h"

#include "DEG_depsgraph.h"
#include "DEG_depsgraph_build.h"
#include "DEG_depsgraph_query.h"

#include "MEM_guardedalloc.h"

#include "MOD_modifiertypes.h"
#include "MOD_ui_common.h"
#include "MOD_util.h"

#include "ptframes/ptframes.h"

/** The last evaluation's timings of an original modifier, in milliseconds (0 before the first);
 * read by the RNA properties evaluation_time and core_time (rna_modifier.c). */
extern "C" void MOD_subdaffector_timings(const ModifierData *md,
                                         float *r_evaluation_ms,
                                         float *r_core_ms);

namespace {

/** The affector's cage: the mesh after its leading deform modifiers and shape keys, before any
 * generative modifier (a trailing Subdivision Surface shows the limit surface, it is not part of
 * the cage). Null when the affector has no evaluated mesh. */
const Mesh *affector_cage_mesh(Object *affector_eval)
{
  if (affector_eval->runtime.mesh_deform_eval != nullptr) {
    return affector_eval->runtime.mesh_deform_eval;
  }
  return BKE_modifier_get_evaluated_mesh_from_evaluated_object(affector_eval);
}

/** Affector space to skin space: the cage follows both objects' current transforms. */
void affector_to_skin(const Object *skin, const Object *affector, float r_mat[4][4])
{
  float world_to_skin[4][4];
  invert_m4_m4(world_to_skin, skin->object_to_world);
  mul_m4_m4m4(r_mat, world_to_skin, affector->object_to_world);
}

/** OpenSubdiv sharpness of an edge crease as a saved file keeps it: Blender 3.4 writes edge
 * creases as 8-bit values (MEdge::crease_legacy = c * 255, truncated) and reads back c' = k / 255.
 * Binding to the crease as the file stores it makes every save and reopen of an unedited affector
 * give the same topology, and an edit below that precision no change (k / 255 truncates back to k,
 * so this is idempotent). 0 when the file would drop the crease. */
float edge_crease_sharpness(const float crease)
{
  const float stored = float(int(clamp_f(crease, 0.0f, 1.0f) * 255.0f)) / 255.0f;
  return stored > 0.0f ? BKE_subdiv_crease_to_sharpness_f(stored) : 0.0f;
}

/** The cage topology (faces, creases as sharpness c*c*10, as the Subdivision Surface modifier
 * maps them; edge creases at the file's precision) of an affector mesh. */
void cage_topology(const Mesh *mesh, ptf::CageTopology &topology)
{
  /* Cleared, not reallocated: every frame checks the affector's topology into the same buffers. */
  topology.vertex_count = mesh->totvert;
  topology.face_sizes.clear();
  topology.face_vertices.clear();
  topology.edge_sharpness.clear();
  topology.vertex_sharpness.clear();
  const blender::Span<MPoly> polys = mesh->polys();
  const blender::Span<MLoop> loops = mesh->loops();
  topology.face_sizes.reserve(polys.size());
  topology.face_vertices.reserve(loops.size());
  for (const MPoly &poly : polys) {
    topology.face_sizes.push_back(poly.totloop);
    for (int i = 0; i < poly.totloop; i++) {
      topology.face_vertices.push_back(int(loops[poly.loopstart + i].v));
    }
  }
  const float *edge_crease = static_cast<const float *>(
      CustomData_get_layer(&mesh->edata, CD_CREASE));
  if (edge_crease != nullptr) {
    const blender::Span<MEdge> edges = mesh->edges();
    for (const int i : edges.index_range()) {
      const float sharpness = edge_crease_sharpness(edge_crease[i]);
      if (sharpness > 0.0f) {
        topology.edge_sharpness.push_back({int(edges[i].v1), int(edges[i].v2), sharpness});
      }
    }
  }
  const float *vert_crease = static_cast<const float *>(
      CustomData_get_layer(&mesh->vdata, CD_CREASE));
  if (vert_crease != nullptr) {
    for (int i = 0; i < mesh->totvert; i++) {
      if (vert_crease[i] > 0.0f) {
        topology.vertex_sharpness.push_back({i, BKE_subdiv_crease_to_sharpness_f(vert_crease[i])});
      }
    }
  }
}

/** Whether the affector mesh has exactly the bound topology (what cage_topology would build),
 * read in place: the per-frame check allocates and copies nothing. */
bool same_topology(const Mesh *mesh, const ptf::CageTopology &bound)
{
  const blender::Span<MPoly> polys = mesh->polys();
  const blender::Span<MLoop> loops = mesh->loops();
  if (mesh->totvert != bound.vertex_count || polys.size() != bound.face_count() ||
      loops.size() != int64_t(bound.face_vertices.size())) {
    return false;
  }
  const int *face_vertex = bound.face_vertices.data();
  for (const int f : polys.index_range()) {
    const MPoly &poly = polys[f];
    if (poly.totloop != bound.face_sizes[size_t(f)]) {
      return false;
    }
    for (int i = 0; i < poly.totloop; i++) {
      if (int(loops[poly.loopstart + i].v) != *face_vertex++) {
        return false;
      }
    }
  }
  size_t next_edge = 0;
  if (const float *crease = static_cast<const float *>(
          CustomData_get_layer(&mesh->edata, CD_CREASE))) {
    const blender::Span<MEdge> edges = mesh->edges();
    for (const int i : edges.index_range()) {
      const float sharpness = edge_crease_sharpness(crease[i]);
      if (sharpness > 0.0f) {
        const ptf::EdgeSharpness now = {int(edges[i].v1), int(edges[i].v2), sharpness};
        if (next_edge >= bound.edge_sharpness.size() ||
            !(bound.edge_sharpness[next_edge] == now)) {
          return false;
        }
        next_edge++;
      }
    }
  }
  size_t next_vertex = 0;
  if (const float *crease = static_cast<const float *>(
          CustomData_get_layer(&mesh->vdata, CD_CREASE))) {
    for (int i = 0; i < mesh->totvert; i++) {
      if (crease[i] > 0.0f) {
        const ptf::VertexSharpness now = {i, BKE_subdiv_crease_to_sharpness_f(crease[i])};
        if (next_vertex >= bound.vertex_sharpness.size() ||
            !(bound.vertex_sharpness[next_vertex] == now)) {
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

/** Cage vertex positions in skin space. */
void cage_positions(const Mesh *mesh, const float mat[4][4], std::vector<float> &r_positions)
{
  const blender::Span<MVert> verts = mesh->verts();
  r_positions.resize(size_t(verts.size()) * 3);
  for (const int i : verts.index_range()) {
    mul_v3_m4v3(&r_positions[size_t(i) * 3], mat, verts[i].co);
  }
}

/** Vertex and face counts, as the shared part asks for them. */
int mesh_vertex_count(const Mesh *mesh)
{
  return mesh->totvert;
}
int mesh_face_count(const Mesh *mesh)
{
  return mesh->totpoly;
}

/** uiItemR's "no flags" in this Blender. */
constexpr auto kUiItemNone = 0;

#include "subd_affector_common.inc"

/** Evaluates the modifier and, for the active depsgraph, keeps the timings on the original. */
void subd_affector_timed(ModifierData *md,
                         const ModifierEvalContext *ctx,
                         BMEditMesh *em,
                         Mesh *mesh,
                         float (*vertexCos)[3],
                         const int verts_num)
{
  const Clock::time_point start = Clock::now();
  timing_begin(md);
  Mesh *mesh_src = MOD_deform_mesh_eval_get(ctx->object, em, mesh, nullptr, verts_num, false);
  if (em != nullptr && mesh_src != nullptr) {
    BKE_mesh_wrapper_ensure_mdata(mesh_src);
  }
  subd_affector_do(md, ctx, mesh_src, vertexCos, verts_num);
  if (!ELEM(mesh_src, nullptr, mesh)) {
    BKE_id_free(nullptr, mesh_src);
  }
  timing_end(md, ctx, start);
}

}  // namespace

void MOD_subdaffector_timings(const ModifierData *md, float *r_evaluation_ms, float *r_core_ms)
{
  read_timings(md, r_evaluation_ms, r_core_ms);
}

static void updateDepsgraph(ModifierData *md, const ModifierUpdateDepsgraphContext *ctx)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  if (smd->affector != nullptr) {
    DEG_add_object_relation(
        ctx->node, smd->affector, DEG_OB_COMP_GEOMETRY, "SubD Affector Modifier");
    DEG_add_object_relation(
        ctx->node, smd->affector, DEG_OB_COMP_TRANSFORM, "SubD Affector Modifier");
    /* Creases shape the limit surface. */
    CustomData_MeshMasks mask = {0};
    mask.vmask = CD_MASK_CREASE;
    mask.emask = CD_MASK_CREASE;
    DEG_add_customdata_mask(ctx->node, smd->affector, &mask);
  }
  DEG_add_depends_on_transform_relation(ctx->node, "SubD Affector Modifier");
}

static void deformVerts(ModifierData *md,
                        const ModifierEvalContext *ctx,
                        Mesh *mesh,
                        float (*vertexCos)[3],
                        int verts_num)
{
  subd_affector_timed(md, ctx, nullptr, mesh, vertexCos, verts_num);
}

static void deformVertsEM(ModifierData *md,
                          const ModifierEvalContext *ctx,
                          BMEditMesh *em,
                          Mesh *mesh,
                          float (*vertexCos)[3],
                          int verts_num)
{
  subd_affector_timed(md, ctx, em, mesh, vertexCos, verts_num);
}

static void panelRegister(ARegionType *region_type)
{
  modifier_panel_register(region_type, eModifierType_SubdAffector, subd_affector_panel_draw);
}

static void blendWrite(BlendWriter *writer, const ID * /*id_owner*/, const ModifierData *md)
{
  const SubdAffectorModifierData *smd = reinterpret_cast<const SubdAffectorModifierData *>(md);
  BLO_write_struct(writer, SubdAffectorModifierData, smd);
  if (smd->bind_data != nullptr) {
    /* One raw blob: the core's versioned, checksummed format (validated when loaded). */
    BLO_write_raw(writer, size_t(smd->bind_data_size), smd->bind_data);
  }
}

static void blendRead(BlendDataReader *reader, ModifierData *md)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  BLO_read_data_address(reader, &smd->bind_data);
  if (smd->bind_data == nullptr) {
    smd->bind_data_size = 0;
  }
  smd->bind_id = new_bind_id(); /* Runtime caches of this session never match a read binding. */
}

ModifierTypeInfo modifierType_SubdAffector = {
    /* name */ N_("SubdAffector"),
    /* structName */ "SubdAffectorModifierData",
    /* structSize */ sizeof(SubdAffectorModifierData),
    /* srna */ &RNA_SubdAffectorModifier,
    /* type */ eModifierTypeType_OnlyDeform,
    /* flags */ eModifierTypeFlag_AcceptsMesh | eModifierTypeFlag_SupportsEditmode,
    /* icon */ ICON_MOD_MESHDEFORM,

    /* copyData */ copy_data,

    /* deformVerts */ deformVerts,
    /* deformMatrices */ nullptr,
    /* deformVertsEM */ deformVertsEM,
    /* deformMatricesEM */ nullptr,
    /* modifyMesh */ nullptr,
    /* modifyGeometrySet */ nullptr,

    /* initData */ init_data,
    /* requiredDataMask */ required_data_mask,
    /* freeData */ free_data,
    /* isDisabled */ is_disabled,
    /* updateDepsgraph */ updateDepsgraph,
    /* dependsOnTime */ nullptr,
    /* dependsOnNormals */ nullptr,
    /* foreachIDLink */ foreach_ID_link,
    /* foreachTexLink */ nullptr,
    /* freeRuntimeData */ free_runtime_data,
    /* panelRegister */ panelRegister,
    /* blendWrite */ blendWrite,
    /* blendRead */ blendRead,
};
