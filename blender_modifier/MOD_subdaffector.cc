/* SPDX-License-Identifier: GPL-2.0-or-later */

/** \file
 * \ingroup modifiers
 *
 * SubD Affector: the mesh follows the Catmull-Clark limit surface of an affector cage, each
 * vertex taking its frame's rotation and translation from the limit surface or the cage
 * (DreamWorks TM 2013-001, "Poly Translation Frames"). This file only converts between Blender
 * and the ptframes core (extern/ptframes), reads vertex groups, reports errors and draws the
 * panel: every computation is the core's. No exception leaves this file.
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

/** Heavy state of an evaluated modifier, kept across evaluations (see MOD_subsurf.cc): the core's
 * deformer for the current binding, and per-vertex buffers reused every frame. */
struct SubdAffectorRuntime {
  unsigned int bind_id = 0;
  int bind_data_size = 0;
  std::unique_ptr<ptf::Deformer> deformer;
  /** Why the stored binding could not be loaded, empty when it could. */
  std::string load_error;
  std::vector<float> cage, translation, rotation, influence;
  /** The affector's topology this frame, checked against the bound one. */
  ptf::CageTopology topology;
  /** Seconds spent in core calls during the current evaluation (evaluated modifiers). */
  double core_seconds = 0.0;
  /** The last evaluation's timings, kept on the original modifier's runtime for RNA (the panel
   * and scripts read the original). Only the active depsgraph writes them. */
  std::atomic<float> evaluation_ms{0.0f};
  std::atomic<float> core_ms{0.0f};
};

using Clock = std::chrono::steady_clock;

/** Adds the time until its end to the evaluation's core time. */
class CoreTimer {
 public:
  explicit CoreTimer(SubdAffectorRuntime *rt) : rt_(rt), start_(Clock::now())
  {
  }
  ~CoreTimer()
  {
    if (rt_ != nullptr) {
      rt_->core_seconds += std::chrono::duration<double>(Clock::now() - start_).count();
    }
  }
  CoreTimer(const CoreTimer &) = delete;
  CoreTimer &operator=(const CoreTimer &) = delete;

 private:
  SubdAffectorRuntime *rt_;
  Clock::time_point start_;
};

SubdAffectorRuntime *runtime_ensure(SubdAffectorModifierData *smd)
{
  if (smd->modifier.runtime == nullptr) {
    smd->modifier.runtime = new (std::nothrow) SubdAffectorRuntime();
  }
  return static_cast<SubdAffectorRuntime *>(smd->modifier.runtime);
}

/** The core's messages start in lower case; the panel's start in upper case. */
std::string sentence(const char *message)
{
  std::string s = message;
  if (!s.empty() && s[0] >= 'a' && s[0] <= 'z') {
    s[0] = char(s[0] - 'a' + 'A');
  }
  return s;
}

/** Frame weights of a frame type (the enum mirrors ptf::FrameType). */
ptf::FrameWeights frame_weights(short frame_type)
{
  switch (frame_type) {
    case MOD_SUBDAFF_FRAME_POLY:
      return ptf::frame_type_weights(ptf::FrameType::Poly);
    case MOD_SUBDAFF_FRAME_LIMIT:
      return ptf::frame_type_weights(ptf::FrameType::Limit);
    default:
      return ptf::frame_type_weights(ptf::FrameType::PolyTranslation);
  }
}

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

/** OpenSubdiv sharpness of an edge crease as a saved file keeps it: Blender 3.4 writes edge creases
 * as 8-bit values (MEdge::crease_legacy = c * 255, truncated) and reads back c' = k / 255. Binding
 * to the crease as the file stores it makes every save and reopen of an unedited affector give the
 * same topology, and an edit below that precision no change (k / 255 truncates back to k, so this
 * is idempotent). 0 when the file would drop the crease. */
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
  return next_edge == bound.edge_sharpness.size() &&
         next_vertex == bound.vertex_sharpness.size() &&
         bound.has_default_rules();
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

enum class GroupWeights { Unset, Missing, Read };

/** Per-vertex weights from a vertex group: the group's weight (inverted on request), 0 outside
 * the group. Unset when no group is named, Missing when the named group does not exist (renamed or
 * deleted): then r_weights is untouched and the caller falls back and warns. */
GroupWeights group_weights(Object *ob,
                           Mesh *mesh,
                           const char *name,
                           const bool invert,
                           const int verts_num,
                           std::vector<float> &r_weights)
{
  if (name[0] == '\0') {
    return GroupWeights::Unset;
  }
  if (BKE_id_defgroup_name_index(static_cast<const ID *>(ob->data), name) == -1) {
    return GroupWeights::Missing;
  }
  const MDeformVert *dvert = nullptr;
  int index = -1;
  MOD_get_vgroup(ob, mesh, name, &dvert, &index);
  r_weights.assign(size_t(verts_num), invert ? 1.0f : 0.0f);
  if (dvert != nullptr && index != -1) {
    for (int i = 0; i < verts_num; i++) {
      const float w = clamp_f(BKE_defvert_find_weight(&dvert[i], index), 0.0f, 1.0f);
      r_weights[size_t(i)] = invert ? 1.0f - w : w;
    }
  }
  return GroupWeights::Read;
}

/** Ends a bind request that failed: the reason stays on the panel until the next bind. */
void fail_bind(SubdAffectorModifierData *smd_orig,
               SubdAffectorModifierData *smd,
               Object *ob,
               const char *reason)
{
  BLI_strncpy(smd_orig->bind_error, reason, sizeof(smd_orig->bind_error));
  smd_orig->flags &= ~MOD_SUBDAFF_BIND;
  smd->flags &= ~MOD_SUBDAFF_BIND;
  BKE_modifier_set_error(ob, &smd->modifier, "Bind failed: %s", smd_orig->bind_error);
}

/** Binds into the original modifier; on failure records why (shown until the next bind). */
void bind_to_affector(SubdAffectorModifierData *smd_orig,
                      SubdAffectorModifierData *smd,
                      Object *ob,
                      const Mesh *cage_mesh,
                      const float mat[4][4],
                      const float (*vertexCos)[3],
                      const int verts_num)
{
  try {
    ptf::Cage cage;
    cage_topology(cage_mesh, cage.topology);
    cage_positions(cage_mesh, mat, cage.positions);
    ptf::BindOptions options;
    options.default_weights = frame_weights(smd->frame_type);
    /* Long binds in background mode report progress on the console. */
    double last_printed = -1.0;
    options.progress = [&](double fraction) {
      if (G.background && (fraction - last_printed >= 0.1 || fraction >= 1.0)) {
        printf("SubD Affector '%s': binding %d%%\n", smd->modifier.name, int(fraction * 100.0));
        fflush(stdout);
        last_printed = fraction;
      }
      return true;
    };
    SubdAffectorRuntime *rt = runtime_ensure(smd);
    std::shared_ptr<const ptf::BindTable> table;
    std::vector<uint8_t> blob;
    std::unique_ptr<ptf::Deformer> deformer;
    {
      CoreTimer timer(rt);
      std::shared_ptr<const ptf::LimitSurface> surface;
      table = std::make_shared<const ptf::BindTable>(ptf::bind_to_limit_surface(
          cage,
          ptf::Span<const float>(&vertexCos[0][0], size_t(verts_num) * 3),
          options,
          &surface));
      blob = ptf::serialize_bind_table(*table);
      /* The deformer of the new binding, from the bind's own table and limit surface: the next
       * evaluation finds it in the runtime (keyed by the blob's checksum and size) instead of
       * parsing the blob and building the limit surface again. */
      deformer = std::make_unique<ptf::Deformer>(table, std::move(surface));
    }

    void *data = MEM_mallocN(blob.size(), "SubdAffector bind data");
    memcpy(data, blob.data(), blob.size());
    if (smd_orig->bind_data != nullptr) {
      MEM_freeN(smd_orig->bind_data);
    }
    smd_orig->bind_data = data;
    smd_orig->bind_data_size = int(blob.size());
    /* The blob's checksum (header bytes 24..27) identifies the binding for runtime caches. */
    memcpy(&smd_orig->bind_id, blob.data() + 24, sizeof(smd_orig->bind_id));
    if (rt != nullptr) {
      rt->deformer = std::move(deformer);
      rt->load_error.clear();
      rt->bind_id = smd_orig->bind_id;
      rt->bind_data_size = smd_orig->bind_data_size;
    }
    smd_orig->bound_verts_num = uint(verts_num);
    smd_orig->bound_affector_verts_num = uint(cage.topology.vertex_count);
    smd_orig->bound_affector_faces_num = uint(cage.topology.face_count());
    smd_orig->bind_error[0] = '\0';
    return;
  }
  catch (const ptf::Error &e) {
    fail_bind(smd_orig, smd, ob, sentence(e.what()).c_str());
  }
  catch (const std::bad_alloc &) {
    fail_bind(smd_orig, smd, ob, "Out of memory");
  }
  catch (const std::exception &e) {
    fail_bind(smd_orig, smd, ob, e.what());
  }
}

/** The deformer of the stored binding, built once per binding; null (with the error set) when
 * the stored data cannot be used. */
const ptf::Deformer *deformer_for(SubdAffectorModifierData *smd, Object *ob)
{
  SubdAffectorRuntime *rt = runtime_ensure(smd);
  if (rt == nullptr) {
    BKE_modifier_set_error(ob, &smd->modifier, "Out of memory");
    return nullptr;
  }
  if (rt->bind_id != smd->bind_id || rt->bind_data_size != smd->bind_data_size ||
      (!rt->deformer && rt->load_error.empty())) {
    rt->deformer.reset();
    rt->load_error.clear();
    rt->bind_id = smd->bind_id;
    rt->bind_data_size = smd->bind_data_size;
    try {
      CoreTimer timer(rt);
      auto table = std::make_shared<const ptf::BindTable>(ptf::deserialize_bind_table(
          static_cast<const uint8_t *>(smd->bind_data), size_t(smd->bind_data_size)));
      rt->deformer = std::make_unique<ptf::Deformer>(table);
    }
    catch (const std::bad_alloc &) {
      rt->load_error = "Out of memory";
    }
    catch (const std::exception &e) {
      rt->load_error = sentence(e.what()) + "; rebind";
    }
  }
  if (!rt->deformer) {
    BKE_modifier_set_error(ob, &smd->modifier, "%s", rt->load_error.c_str());
  }
  return rt->deformer.get();
}

void subd_affector_do(ModifierData *md,
                      const ModifierEvalContext *ctx,
                      Mesh *mesh,
                      float (*vertexCos)[3],
                      const int verts_num)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  Object *ob = ctx->object;

  /* Unbind requested: free the original's data (only the active depsgraph may write it). */
  if (!(smd->flags & MOD_SUBDAFF_BIND)) {
    if (smd->bind_data != nullptr) {
      if (!DEG_is_active(ctx->depsgraph)) {
        BKE_modifier_set_error(ob, md, "Attempt to unbind from inactive dependency graph");
        return;
      }
      SubdAffectorModifierData *smd_orig = reinterpret_cast<SubdAffectorModifierData *>(
          BKE_modifier_get_original(ob, md));
      MEM_SAFE_FREE(smd_orig->bind_data);
      smd_orig->bind_data_size = 0;
      smd_orig->bound_verts_num = 0;
    }
    else if (smd->bind_error[0] != '\0') {
      BKE_modifier_set_error(ob, md, "Bind failed: %s", smd->bind_error);
    }
    return;
  }

  Object *affector = smd->affector;
  const Mesh *cage_mesh = nullptr;
  const char *problem = nullptr;
  if (affector == nullptr) {
    problem = "No affector object";
  }
  else if (affector->type != OB_MESH) {
    problem = "Affector is not a mesh";
  }
  else if ((cage_mesh = affector_cage_mesh(affector)) == nullptr) {
    problem = "Affector has no evaluated mesh (is it hidden or disabled in viewports?)";
  }
  else if (cage_mesh->totpoly == 0) {
    problem = "Affector has no faces";
  }
  if (problem != nullptr) {
    if (smd->bind_data == nullptr && DEG_is_active(ctx->depsgraph)) {
      /* A bind was asked for and cannot happen: end the request (the panel offers Bind again)
       * rather than bind later, in whatever pose the affector has when it becomes usable. */
      fail_bind(reinterpret_cast<SubdAffectorModifierData *>(BKE_modifier_get_original(ob, md)),
                smd,
                ob,
                problem);
    }
    else {
      BKE_modifier_set_error(ob, md, "%s", problem);
    }
    return;
  }
  float mat[4][4];
  affector_to_skin(ob, affector, mat);

  /* Bind requested and not bound yet: bind, and leave this evaluation's positions alone. */
  if (smd->bind_data == nullptr) {
    if (!DEG_is_active(ctx->depsgraph)) {
      BKE_modifier_set_error(ob, md, "Attempt to bind from inactive dependency graph");
      return;
    }
    SubdAffectorModifierData *smd_orig = reinterpret_cast<SubdAffectorModifierData *>(
        BKE_modifier_get_original(ob, md));
    bind_to_affector(smd_orig, smd, ob, cage_mesh, mat, vertexCos, verts_num);
    return;
  }

  /* Bound: the inputs must still be the ones bound. */
  if (smd->bound_verts_num != uint(verts_num)) {
    BKE_modifier_set_error(
        ob, md, "Vertices changed from %u to %u", smd->bound_verts_num, uint(verts_num));
    return;
  }
  if (smd->bound_affector_verts_num != uint(cage_mesh->totvert)) {
    BKE_modifier_set_error(ob,
                           md,
                           "Affector vertices changed from %u to %u",
                           smd->bound_affector_verts_num,
                           uint(cage_mesh->totvert));
    return;
  }
  if (smd->bound_affector_faces_num != uint(cage_mesh->totpoly)) {
    BKE_modifier_set_error(ob,
                           md,
                           "Affector faces changed from %u to %u",
                           smd->bound_affector_faces_num,
                           uint(cage_mesh->totpoly));
    return;
  }
  const ptf::Deformer *deformer = deformer_for(smd, ob);
  if (deformer == nullptr) {
    return;
  }
  SubdAffectorRuntime *rt = static_cast<SubdAffectorRuntime *>(md->runtime);
  try {
    const ptf::CageTopology &bound = deformer->table().rest_cage().topology;
    if (!same_topology(cage_mesh, bound)) {
      /* The core's check names what changed. */
      cage_topology(cage_mesh, rt->topology);
      ptf::check_same_topology(bound, rt->topology);
    }
    cage_positions(cage_mesh, mat, rt->cage);

    ptf::DeformInputs in;
    in.cage_positions = rt->cage;
    in.skin_positions = ptf::Span<const float>(&vertexCos[0][0], size_t(verts_num) * 3);
    const ptf::FrameWeights defaults = frame_weights(smd->frame_type);
    /* A named group that no longer exists (renamed, deleted) falls back to the frame type (or, for
     * the influence group, to full influence, as Surface Deform does) and says so. */
    const char *missing = nullptr;
    const struct {
      const char *name;
      bool invert;
      std::vector<float> *weights;
      ptf::Span<const float> *span;
      std::optional<float> *uniform; /* null for the influence group: no influence means 1 */
      float fallback;
    } groups[] = {
        {smd->translation_defgrp_name,
         bool(smd->flags & MOD_SUBDAFF_INVERT_TRANSLATION_VGROUP),
         &rt->translation,
         &in.translation_weights,
         &in.uniform_translation_weight,
         defaults.translation},
        {smd->rotation_defgrp_name,
         bool(smd->flags & MOD_SUBDAFF_INVERT_ROTATION_VGROUP),
         &rt->rotation,
         &in.rotation_weights,
         &in.uniform_rotation_weight,
         defaults.rotation},
        {smd->defgrp_name,
         bool(smd->flags & MOD_SUBDAFF_INVERT_VGROUP),
         &rt->influence,
         &in.influence,
         nullptr,
         1.0f},
    };
    for (const auto &g : groups) {
      const GroupWeights got = group_weights(ob, mesh, g.name, g.invert, verts_num, *g.weights);
      if (got == GroupWeights::Read) {
        *g.span = *g.weights;
      }
      else if (g.uniform != nullptr) {
        /* No per-vertex array: the core applies the frame type's weight to every vertex. */
        *g.uniform = g.fallback;
      }
      if (got == GroupWeights::Missing && missing == nullptr) {
        missing = g.name;
      }
    }
    in.strength = clamp_f(smd->strength, 0.0f, 1.0f);
    in.offsets = (smd->flags & MOD_SUBDAFF_DYNAMIC_BIND) ? ptf::OffsetSource::Input :
                                                           ptf::OffsetSource::Bind;
    /* In place: the core validates everything before it writes. */
    {
      CoreTimer timer(rt);
      deformer->deform(in, ptf::Span<float>(&vertexCos[0][0], size_t(verts_num) * 3));
    }
    if (missing != nullptr) {
      BKE_modifier_set_warning(ob,
                               md,
                               "Vertex group \"%s\" not found: using the frame type; rename it "
                               "back or pick another group",
                               missing);
    }
  }
  catch (const ptf::Error &e) {
    BKE_modifier_set_error(ob, md, "%s", sentence(e.what()).c_str());
  }
  catch (const std::bad_alloc &) {
    BKE_modifier_set_error(ob, md, "Out of memory");
  }
  catch (const std::exception &e) {
    BKE_modifier_set_error(ob, md, "%s", e.what());
  }
}

/** Evaluates the modifier and, for the active depsgraph, keeps the timings on the original. */
void subd_affector_timed(ModifierData *md,
                         const ModifierEvalContext *ctx,
                         BMEditMesh *em,
                         Mesh *mesh,
                         float (*vertexCos)[3],
                         const int verts_num)
{
  const Clock::time_point start = Clock::now();
  SubdAffectorRuntime *rt = runtime_ensure(reinterpret_cast<SubdAffectorModifierData *>(md));
  if (rt != nullptr) {
    rt->core_seconds = 0.0;
  }
  Mesh *mesh_src = MOD_deform_mesh_eval_get(ctx->object, em, mesh, nullptr, verts_num, false);
  if (em != nullptr && mesh_src != nullptr) {
    BKE_mesh_wrapper_ensure_mdata(mesh_src);
  }
  subd_affector_do(md, ctx, mesh_src, vertexCos, verts_num);
  if (!ELEM(mesh_src, nullptr, mesh)) {
    BKE_id_free(nullptr, mesh_src);
  }
  if (rt == nullptr || !DEG_is_active(ctx->depsgraph)) {
    return;
  }
  SubdAffectorModifierData *smd_orig = reinterpret_cast<SubdAffectorModifierData *>(
      BKE_modifier_get_original(ctx->object, md));
  if (SubdAffectorRuntime *rt_orig = runtime_ensure(smd_orig)) {
    const double seconds = std::chrono::duration<double>(Clock::now() - start).count();
    rt_orig->evaluation_ms.store(float(seconds * 1e3), std::memory_order_relaxed);
    rt_orig->core_ms.store(float(rt->core_seconds * 1e3), std::memory_order_relaxed);
  }
}

}  // namespace

void MOD_subdaffector_timings(const ModifierData *md, float *r_evaluation_ms, float *r_core_ms)
{
  const auto *rt = static_cast<const SubdAffectorRuntime *>(md->runtime);
  *r_evaluation_ms = rt ? rt->evaluation_ms.load(std::memory_order_relaxed) : 0.0f;
  *r_core_ms = rt ? rt->core_ms.load(std::memory_order_relaxed) : 0.0f;
}

static void initData(ModifierData *md)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  BLI_assert(MEMCMP_STRUCT_AFTER_IS_ZERO(smd, modifier));
  MEMCPY_STRUCT_AFTER(smd, DNA_struct_default_get(SubdAffectorModifierData), modifier);
}

static void freeRuntimeData(void *runtime_data)
{
  delete static_cast<SubdAffectorRuntime *>(runtime_data);
}

static void freeData(ModifierData *md)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  MEM_SAFE_FREE(smd->bind_data);
  smd->bind_data_size = 0;
  freeRuntimeData(md->runtime);
  md->runtime = nullptr;
}

static void copyData(const ModifierData *md, ModifierData *target, const int flag)
{
  const SubdAffectorModifierData *smd = reinterpret_cast<const SubdAffectorModifierData *>(md);
  SubdAffectorModifierData *tsmd = reinterpret_cast<SubdAffectorModifierData *>(target);

  BKE_modifier_copydata_generic(md, target, flag);
  /* The binding is copied with the modifier (duplicate object, copy modifier). */
  if (smd->bind_data != nullptr) {
    tsmd->bind_data = MEM_dupallocN(smd->bind_data);
  }
}

static void requiredDataMask(ModifierData *md, CustomData_MeshMasks *r_cddata_masks)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  if (smd->defgrp_name[0] != '\0' || smd->translation_defgrp_name[0] != '\0' ||
      smd->rotation_defgrp_name[0] != '\0') {
    r_cddata_masks->vmask |= CD_MASK_MDEFORMVERT;
  }
}

static bool isDisabled(const Scene * /*scene*/, ModifierData *md, bool /*useRenderParams*/)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  /* Without an affector there is nothing to do, unless a binding exists (its panel then says
   * what is missing) or a bind was asked for. */
  return smd->affector == nullptr && smd->bind_data == nullptr &&
         !(smd->flags & MOD_SUBDAFF_BIND) && smd->bind_error[0] == '\0';
}

static void foreachIDLink(ModifierData *md, Object *ob, IDWalkFunc walk, void *userData)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  walk(userData, ob, (ID **)&smd->affector, IDWALK_NOP);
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

static void panel_draw(const bContext * /*C*/, Panel *panel)
{
  uiLayout *layout = panel->layout;
  PointerRNA ob_ptr;
  PointerRNA *ptr = modifier_panel_get_property_pointers(panel, &ob_ptr);
  const bool is_bound = RNA_boolean_get(ptr, "is_bound");
  PointerRNA affector_ptr = RNA_pointer_get(ptr, "affector");

  uiLayoutSetPropSep(layout, true);

  uiLayout *col = uiLayoutColumn(layout, false);
  uiLayoutSetEnabled(col, !is_bound);
  uiItemR(col, ptr, "affector", 0, nullptr, ICON_NONE);

  uiItemR(layout, ptr, "frame_type", 0, nullptr, ICON_NONE);
  modifier_vgroup_ui(layout,
                     ptr,
                     &ob_ptr,
                     "translation_vertex_group",
                     "invert_translation_vertex_group",
                     IFACE_("Translation"));
  modifier_vgroup_ui(layout,
                     ptr,
                     &ob_ptr,
                     "rotation_vertex_group",
                     "invert_rotation_vertex_group",
                     IFACE_("Rotation"));

  uiItemR(layout, ptr, "use_dynamic_bind", 0, nullptr, ICON_NONE);
  uiItemR(layout, ptr, "strength", 0, nullptr, ICON_NONE);
  modifier_vgroup_ui(layout, ptr, &ob_ptr, "vertex_group", "invert_vertex_group", nullptr);

  uiItemS(layout);
  col = uiLayoutColumn(layout, false);
  if (is_bound) {
    uiItemO(col, IFACE_("Unbind"), ICON_NONE, "OBJECT_OT_subd_affector_bind");
  }
  else {
    uiLayoutSetActive(col, !RNA_pointer_is_null(&affector_ptr));
    uiItemO(col, IFACE_("Bind"), ICON_NONE, "OBJECT_OT_subd_affector_bind");
  }
  const float evaluation_ms = RNA_float_get(ptr, "evaluation_time");
  if (is_bound && evaluation_ms > 0.0f) {
    /* What the modifier costs per frame, and how much of it is the core's deformation. */
    char text[128];
    BLI_snprintf(text,
                 sizeof(text),
                 TIP_("Last evaluation %.2f ms, core %.2f ms"),
                 evaluation_ms,
                 RNA_float_get(ptr, "core_time"));
    uiItemL(col, text, ICON_TIME);
  }
  modifier_panel_end(layout, ptr);
}

static void panelRegister(ARegionType *region_type)
{
  modifier_panel_register(region_type, eModifierType_SubdAffector, panel_draw);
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
}

ModifierTypeInfo modifierType_SubdAffector = {
    /* name */ N_("SubdAffector"),
    /* structName */ "SubdAffectorModifierData",
    /* structSize */ sizeof(SubdAffectorModifierData),
    /* srna */ &RNA_SubdAffectorModifier,
    /* type */ eModifierTypeType_OnlyDeform,
    /* flags */ eModifierTypeFlag_AcceptsMesh | eModifierTypeFlag_SupportsEditmode,
    /* icon */ ICON_MOD_MESHDEFORM,

    /* copyData */ copyData,

    /* deformVerts */ deformVerts,
    /* deformMatrices */ nullptr,
    /* deformVertsEM */ deformVertsEM,
    /* deformMatricesEM */ nullptr,
    /* modifyMesh */ nullptr,
    /* modifyGeometrySet */ nullptr,

    /* initData */ initData,
    /* requiredDataMask */ requiredDataMask,
    /* freeData */ freeData,
    /* isDisabled */ isDisabled,
    /* updateDepsgraph */ updateDepsgraph,
    /* dependsOnTime */ nullptr,
    /* dependsOnNormals */ nullptr,
    /* foreachIDLink */ foreachIDLink,
    /* foreachTexLink */ nullptr,
    /* freeRuntimeData */ freeRuntimeData,
    /* panelRegister */ panelRegister,
    /* blendWrite */ blendWrite,
    /* blendRead */ blendRead,
};
