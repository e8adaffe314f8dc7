/* SPDX-License-Identifier: GPL-2.0-or-later */

/** \file
 * \ingroup modifiers
 *
 * The SubD Affector's Blender-version-independent part, shared by the modifier of every Blender
 * ptframes patches (blender_modifier/<version>/MOD_subdaffector.cc, each of which includes this
 * file inside its anonymous namespace). Everything here calls only functions whose signatures are
 * the same in Blender 3.4 and 4.3; what differs (mesh access, the affector's transform, creases,
 * the callbacks' signatures, the panel, file I/O) is the including file's small layer, which
 * defines before the #include:
 *
 *   const Mesh *affector_cage_mesh(Object *affector_eval);
 *   void affector_to_skin(const Object *skin, const Object *affector, float r_mat[4][4]);
 *   int mesh_vertex_count(const Mesh *mesh);
 *   int mesh_face_count(const Mesh *mesh);
 *   void cage_topology(const Mesh *mesh, ptf::CageTopology &topology);
 *   bool same_topology(const Mesh *mesh, const ptf::CageTopology &bound);
 *       (faces and creases equal, rules other than the boundary's OpenSubdiv's defaults)
 *   void cage_positions(const Mesh *mesh, const float mat[4][4], std::vector<float> &r_positions);
 *   constexpr auto kUiItemNone;  (uiItemR's "no flags": 0 in 3.4, UI_ITEM_NONE in 4.x)
 *
 * No exception leaves this file.
 */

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
  explicit CoreTimer(SubdAffectorRuntime *rt) : rt_(rt), start_(Clock::now()) {}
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

/** The cage's boundary rule: the Subdivision Surface modifier's Boundary Smooth ("All" is
 * OpenSubdiv's edge-only rule, "Keep Corners" edge-and-corner). */
ptf::BoundaryInterpolation boundary_rule(const SubdAffectorModifierData *smd)
{
  return smd->boundary_smooth == MOD_SUBDAFF_BOUNDARY_SMOOTH_PRESERVE_CORNERS ?
             ptf::BoundaryInterpolation::EdgeAndCorner :
             ptf::BoundaryInterpolation::EdgeOnly;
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

/** A bind_id that no other binding of this Blender session has (never 0, a fresh runtime's): given
 * at every bind and whenever a file is read (blend_read), so a runtime cache is never reused for
 * another binding. A checksum of the bind data would do the same until two bindings collided. */
unsigned int new_bind_id()
{
  static std::atomic<unsigned int> last{0};
  unsigned int id;
  do {
    id = ++last;
  } while (id == 0);
  return id;
}

/** The limit surfaces of this Blender session, shared by topology and options: several modifiers
 * on one affector (a file load, many skins bound to one cage) build its surface once. Held
 * weakly, so an affector no deformer uses anymore frees its surface. */
ptf::LimitSurfaceCache &session_surfaces()
{
  static ptf::LimitSurfaceCache cache;
  return cache;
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
    cage.topology.boundary = boundary_rule(smd);
    cage_positions(cage_mesh, mat, cage.positions);
    ptf::BindOptions options;
    options.default_weights = frame_weights(smd->frame_type);
    ptf::BindInputs inputs;
    inputs.cage_positions = cage.positions;
    /* Long binds in background mode report progress on the console. */
    double last_printed = -1.0;
    inputs.progress = [&](double fraction) {
      if (G.background && (fraction - last_printed >= 0.1 || fraction >= 1.0)) {
        printf("SubD Affector '%s': binding %d%%\n", smd->modifier.name, int(fraction * 100.0));
        fflush(stdout);
        last_printed = fraction;
      }
      return true;
    };
    SubdAffectorRuntime *rt = runtime_ensure(smd);
    std::shared_ptr<const ptf::BindTable> table;
    /* The bind data, written straight into the memory the .blend keeps (freed if anything below
     * throws). */
    std::unique_ptr<void, void (*)(void *)> data(nullptr, [](void *p) { MEM_freeN(p); });
    size_t data_size = 0;
    std::unique_ptr<ptf::Deformer> deformer;
    {
      CoreTimer timer(rt);
      /* The limit surface first (validating the topology), then the bind over it. */
      std::shared_ptr<const ptf::LimitSurface> surface = session_surfaces().get(cage.topology);
      table = std::make_shared<const ptf::BindTable>(
          ptf::bind(*surface,
                    ptf::Span<const float>(&vertexCos[0][0], size_t(verts_num) * 3),
                    inputs,
                    options));
      data_size = ptf::serialized_size(*table);
      if (data_size > size_t(INT_MAX)) {
        throw ptf::Error(ptf::ErrorCode::ResourceLimit,
                         "the bind data would be over 2 GB, more than a modifier can store");
      }
      data.reset(MEM_mallocN(data_size, "SubdAffector bind data"));
      if (data == nullptr) {
        throw std::bad_alloc();
      }
      ptf::serialize_bind_table(*table, static_cast<uint8_t *>(data.get()));
      /* The deformer of the new binding, from the bind's own table and limit surface: the next
       * evaluation finds it in the runtime (keyed by the blob's checksum and size) instead of
       * parsing the blob and building the limit surface again. */
      deformer = std::make_unique<ptf::Deformer>(table, std::move(surface));
    }

    if (smd_orig->bind_data != nullptr) {
      MEM_freeN(smd_orig->bind_data);
    }
    smd_orig->bind_data = data.release();
    smd_orig->bind_data_size = int(data_size);
    smd_orig->bind_id = new_bind_id();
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
      (!rt->deformer && rt->load_error.empty()))
  {
    rt->deformer.reset();
    rt->load_error.clear();
    rt->bind_id = smd->bind_id;
    rt->bind_data_size = smd->bind_data_size;
    try {
      CoreTimer timer(rt);
      auto table = std::make_shared<const ptf::BindTable>(ptf::deserialize_bind_table(
          static_cast<const uint8_t *>(smd->bind_data), size_t(smd->bind_data_size)));
      rt->deformer = std::make_unique<ptf::Deformer>(
          table, session_surfaces().get(table->rest_cage().topology, table->surface_options()));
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

/** Unbind requested: frees the original's binding (only the active depsgraph may write it), or
 * reports why the last bind failed. */
void unbind_or_report(SubdAffectorModifierData *smd,
                      ModifierData *md,
                      const ModifierEvalContext *ctx)
{
  Object *ob = ctx->object;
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
}

/** What keeps the affector from being used (the panel's message), or null with its evaluated
 * mesh in r_cage_mesh. */
const char *affector_problem(Object *affector, const Mesh **r_cage_mesh)
{
  if (affector == nullptr) {
    return "No affector object";
  }
  if (affector->type != OB_MESH) {
    return "Affector is not a mesh";
  }
  if ((*r_cage_mesh = affector_cage_mesh(affector)) == nullptr) {
    return "Affector has no evaluated mesh (is it hidden or disabled in viewports?)";
  }
  if (mesh_face_count(*r_cage_mesh) == 0) {
    return "Affector has no faces";
  }
  return nullptr;
}

/** Whether the skin and the affector have the vertex and face counts they were bound with; else
 * the modifier reports which changed. */
bool counts_match_binding(const SubdAffectorModifierData *smd,
                          Object *ob,
                          ModifierData *md,
                          const Mesh *cage_mesh,
                          const int verts_num)
{
  const struct {
    const char *what;
    unsigned int bound, now;
  } counts[] = {
      {"Vertices", smd->bound_verts_num, uint(verts_num)},
      {"Affector vertices", smd->bound_affector_verts_num, uint(mesh_vertex_count(cage_mesh))},
      {"Affector faces", smd->bound_affector_faces_num, uint(mesh_face_count(cage_mesh))},
  };
  for (const auto &c : counts) {
    if (c.bound != c.now) {
      BKE_modifier_set_error(ob, md, "%s changed from %u to %u", c.what, c.bound, c.now);
      return false;
    }
  }
  return true;
}

/** The deform's per-vertex weights from the modifier's vertex groups into `in`. A named group
 * that no longer exists (renamed, deleted) falls back to the frame type (or, for the influence
 * group, to full influence, as Surface Deform does); returns the first such name, or null. */
const char *read_vertex_groups(const SubdAffectorModifierData *smd,
                               SubdAffectorRuntime *rt,
                               Object *ob,
                               Mesh *mesh,
                               const int verts_num,
                               ptf::DeformInputs &in)
{
  const ptf::FrameWeights defaults = frame_weights(smd->frame_type);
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
  const char *missing = nullptr;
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
  return missing;
}

/** Bound and counts unchanged: deforms vertexCos in place, or reports why not (the core
 * validates everything before it writes, so an error leaves the positions as they came). */
void deform_bound(SubdAffectorModifierData *smd,
                  ModifierData *md,
                  Object *ob,
                  Mesh *mesh,
                  const Mesh *cage_mesh,
                  const float mat[4][4],
                  float (*vertexCos)[3],
                  const int verts_num)
{
  const ptf::Deformer *deformer = deformer_for(smd, ob);
  if (deformer == nullptr) {
    return;
  }
  SubdAffectorRuntime *rt = static_cast<SubdAffectorRuntime *>(md->runtime);
  try {
    const ptf::CageTopology &bound = deformer->table().rest_cage().topology;
    if (!same_topology(cage_mesh, bound)) {
      /* The core's check names what changed (the boundary rule is checked on its own below). */
      cage_topology(cage_mesh, rt->topology);
      rt->topology.boundary = bound.boundary;
      ptf::check_same_topology(bound, rt->topology);
    }
    if (bound.boundary != boundary_rule(smd)) {
      BKE_modifier_set_error(
          ob, md, "Boundary Smooth changed since bind: set it back or bind again");
      return;
    }
    cage_positions(cage_mesh, mat, rt->cage);

    ptf::DeformInputs in;
    in.cage_positions = rt->cage;
    in.skin_positions = ptf::Span<const float>(&vertexCos[0][0], size_t(verts_num) * 3);
    const char *missing = read_vertex_groups(smd, rt, ob, mesh, verts_num, in);
    in.strength = clamp_f(smd->strength, 0.0f, 1.0f);
    in.offsets = (smd->flags & MOD_SUBDAFF_DYNAMIC_BIND) ? ptf::OffsetSource::Input :
                                                           ptf::OffsetSource::Bind;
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

/** One evaluation: unbind, bind, or deform vertexCos in place. */
void subd_affector_do(ModifierData *md,
                      const ModifierEvalContext *ctx,
                      Mesh *mesh,
                      float (*vertexCos)[3],
                      const int verts_num)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  Object *ob = ctx->object;
  if (!(smd->flags & MOD_SUBDAFF_BIND)) {
    unbind_or_report(smd, md, ctx);
    return;
  }
  Object *affector = smd->affector;
  const Mesh *cage_mesh = nullptr;
  if (const char *problem = affector_problem(affector, &cage_mesh)) {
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
  if (counts_match_binding(smd, ob, md, cage_mesh, verts_num)) {
    deform_bound(smd, md, ob, mesh, cage_mesh, mat, vertexCos, verts_num);
  }
}

/** Starts an evaluation's timing (call before subd_affector_do). */
void timing_begin(ModifierData *md)
{
  if (SubdAffectorRuntime *rt = runtime_ensure(reinterpret_cast<SubdAffectorModifierData *>(md))) {
    rt->core_seconds = 0.0;
  }
}

/** Ends an evaluation begun at `start`: for the active depsgraph, keeps the timings on the
 * original modifier (what RNA's evaluation_time and core_time read). */
void timing_end(ModifierData *md, const ModifierEvalContext *ctx, const Clock::time_point start)
{
  const auto *rt = static_cast<const SubdAffectorRuntime *>(md->runtime);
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

/** The last evaluation's timings of an original modifier, in milliseconds (0 before the first):
 * the body of each layer's MOD_subdaffector_timings (what RNA reads). */
void read_timings(const ModifierData *md, float *r_evaluation_ms, float *r_core_ms)
{
  const auto *rt = static_cast<const SubdAffectorRuntime *>(md->runtime);
  *r_evaluation_ms = rt ? rt->evaluation_ms.load(std::memory_order_relaxed) : 0.0f;
  *r_core_ms = rt ? rt->core_ms.load(std::memory_order_relaxed) : 0.0f;
}

/* Callbacks whose bodies are the same in every Blender (the including file names them in its
 * ModifierTypeInfo). */

void init_data(ModifierData *md)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  BLI_assert(MEMCMP_STRUCT_AFTER_IS_ZERO(smd, modifier));
  MEMCPY_STRUCT_AFTER(smd, DNA_struct_default_get(SubdAffectorModifierData), modifier);
}

void free_runtime_data(void *runtime_data)
{
  delete static_cast<SubdAffectorRuntime *>(runtime_data);
}

void free_data(ModifierData *md)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  MEM_SAFE_FREE(smd->bind_data);
  smd->bind_data_size = 0;
  free_runtime_data(md->runtime);
  md->runtime = nullptr;
}

void copy_data(const ModifierData *md, ModifierData *target, const int flag)
{
  const SubdAffectorModifierData *smd = reinterpret_cast<const SubdAffectorModifierData *>(md);
  SubdAffectorModifierData *tsmd = reinterpret_cast<SubdAffectorModifierData *>(target);

  BKE_modifier_copydata_generic(md, target, flag);
  /* The binding is copied with the modifier (duplicate object, copy modifier). */
  if (smd->bind_data != nullptr) {
    tsmd->bind_data = MEM_dupallocN(smd->bind_data);
  }
}

void required_data_mask(ModifierData *md, CustomData_MeshMasks *r_cddata_masks)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  if (smd->defgrp_name[0] != '\0' || smd->translation_defgrp_name[0] != '\0' ||
      smd->rotation_defgrp_name[0] != '\0')
  {
    r_cddata_masks->vmask |= CD_MASK_MDEFORMVERT;
  }
}

bool is_disabled(const Scene * /*scene*/, ModifierData *md, bool /*use_render_params*/)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  /* Without an affector there is nothing to do, unless a binding exists (its panel then says
   * what is missing) or a bind was asked for. */
  return smd->affector == nullptr && smd->bind_data == nullptr &&
         !(smd->flags & MOD_SUBDAFF_BIND) && smd->bind_error[0] == '\0';
}

void foreach_ID_link(ModifierData *md, Object *ob, IDWalkFunc walk, void *user_data)
{
  SubdAffectorModifierData *smd = reinterpret_cast<SubdAffectorModifierData *>(md);
  walk(user_data, ob, (ID **)&smd->affector, IDWALK_NOP);
}

/** The modifier's panel (the same widgets in every Blender; kUiItemNone is the layer's). */
void subd_affector_panel_draw(const bContext * /*C*/, Panel *panel)
{
  uiLayout *layout = panel->layout;
  PointerRNA ob_ptr;
  PointerRNA *ptr = modifier_panel_get_property_pointers(panel, &ob_ptr);
  const bool is_bound = RNA_boolean_get(ptr, "is_bound");
  PointerRNA affector_ptr = RNA_pointer_get(ptr, "affector");

  uiLayoutSetPropSep(layout, true);

  uiLayout *col = uiLayoutColumn(layout, false);
  uiLayoutSetEnabled(col, !is_bound);
  uiItemR(col, ptr, "affector", kUiItemNone, nullptr, ICON_NONE);
  uiItemR(col, ptr, "boundary_smooth", kUiItemNone, nullptr, ICON_NONE);

  uiItemR(layout, ptr, "frame_type", kUiItemNone, nullptr, ICON_NONE);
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

  uiItemR(layout, ptr, "use_dynamic_bind", kUiItemNone, nullptr, ICON_NONE);
  uiItemR(layout, ptr, "strength", kUiItemNone, nullptr, ICON_NONE);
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
