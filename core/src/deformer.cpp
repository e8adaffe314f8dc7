// The Deformer's API: building its runtime cache from a binding (deformer_layout.cpp does the
// work), the inputs of a deform checked before the first write, the pose prepared (control points
// of the patches in use, cage sub-quad corners), and the kernel run over the groups.
//
// Per skin vertex: the limit frame (a specialised bicubic B-spline evaluation for regular
// patches, OpenSubdiv's generic basis for Gregory end caps), the cage frame (bilinear on the ptex
// sub-quad), the weighted mix and the rest-frame offset (deformer.h has the formula). Skin
// vertices are laid out by patch in groups of kernel::kLanes (deform_kernel.h); the vectorised
// kernel deforms a group of a regular patch at once and hands back the vertices it cannot finish
// (fractional rotation weights, degenerate derivatives, Gregory patches), which the per-vertex path
// (deformer_scalar.cpp) deforms one by one with the same rules.
#include "ptframes/deformer.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "deform_kernel.h"
#include "deformer_state.h"
#include "limit_surface_impl.h"
#include "make_error.h"
#include "ptframes/error.h"
#include "scalar_rules.h"
#include "vec.h"

namespace ptf {

struct Deformer::Impl : DeformerState {
  /// The table's default weights when every vertex has the same (a frame type bound for the whole
  /// skin, the modifier's usual case): deforms then splat them instead of gathering #N of each.
  std::optional<float> uniform_t, uniform_r;
  /// The surface the deformer was given, kept alive when it reads its deeper copy: a host's
  /// LimitSurfaceCache then hands the next deformer of the affector the same surface, whose
  /// deeper copy it shares, instead of building both again.
  std::shared_ptr<const LimitSurface> given_surface;
};

namespace {

/// The common value of w, or none when it has two.
std::optional<float> common_value(const std::vector<float>& w) {
  if (w.empty()) return std::nullopt;
  for (const float x : w)
    if (x != w[0]) return std::nullopt;
  return w[0];
}

/// The cage's ptex sub-quad p of a pose: 12 floats, its (0,0) corner and the offsets of the other
/// three from it, taken in double (kernel::Pose::corners).
void ptex_quad(const LimitSurface& surface, const float* cage_P, int p, float o[12]) {
  double q[4][3];
  surface.cage_quad_corners(cage_P, p, q);
  for (int c = 0; c < 3; ++c) {
    o[c] = float(q[0][c]);
    for (int k = 1; k < 4; ++k) o[3 * k + c] = float(q[k][c] - q[0][c]);
  }
}

/// The cage sub-quads [q0, q1) of `quads` (ptex faces) into out (12 floats each, as
/// kernel::Pose::corners): a quad face's corners directly, an n-gon's sub-quad by the general rule.
void ptex_corners(const LimitSurface& surface, const std::vector<std::array<int32_t, 4>>& quad,
                  const std::vector<int>& quads, int q0, int q1, const float* cage_P, float* out,
                  bool nested) {
  const int grain = nested ? 512 : std::max(1, q1 - q0);
  tbb::parallel_for(tbb::blocked_range<int>(q0, q1, grain), [&](const tbb::blocked_range<int>& r) {
    for (int k = r.begin(); k < r.end(); ++k) {
      const int p = quads[static_cast<size_t>(k)];
      float* o = out + 12 * static_cast<size_t>(k);
      const std::array<int32_t, 4>& v = quad[static_cast<size_t>(p)];
      if (v[0] < 0) {
        ptex_quad(surface, cage_P, p, o);
        continue;
      }
      const float* c0 = cage_P + 3 * static_cast<size_t>(v[0]);
      for (int c = 0; c < 3; ++c) {
        o[c] = c0[c];
        for (int m = 1; m < 4; ++m)
          o[3 * m + c] = float(double(cage_P[3 * static_cast<size_t>(v[m]) + c]) - double(c0[c]));
      }
    }
  });
}

/// The surface a deformer of binding t reads: `given`, or its deeper copy
/// (LimitSurfaceImpl::deeper) where t is dense beside a vertex above kShallowValence, so dense
/// that a regular patch of the deeper copy there would hold kRootedBelow vertices or more (which
/// find_patches evaluates from its own 16 points). Elsewhere the two give a deformer the same
/// work: the deeper copy's sparse patches are evaluated from their depth-2 roots, the exact
/// patches the given surface has. Under an exact patch of depth 2, the deeper copy's regular
/// patches are its quarters away from the extraordinary corner, halved at each level (depths 3 to
/// deeper_isolation), around an exact patch of that depth: each vertex is counted in the quarter
/// it lies in.
std::shared_ptr<const LimitSurface> surface_for(std::shared_ptr<const LimitSurface> given,
                                                const BindTable& t) {
  const LimitSurfaceImpl& S = surface_impl(*given);
  if (S.deeper_isolation == 0) return given;
  // The ptex faces holding an exact patch above kShallowValence: the only ones to look up.
  std::vector<char> high(S.ptex_to_face.size(), 0);
  const Far::PatchTable& pt = *S.patches;
  for (int a = 0, global = 0; a < pt.GetNumPatchArrays(); ++a)
    for (int j = 0; j < pt.GetNumPatches(a); ++j, ++global) {
      const int e = S.exact_of_patch[static_cast<size_t>(global)];
      if (e >= 0 && S.exact_patches[static_cast<size_t>(e)].valence > S.kShallowValence)
        high[static_cast<size_t>(pt.GetPatchParam(a, j).GetFaceId())] = 1;
    }
  const int levels = S.deeper_isolation - S.smooth_isolation;  // of regular quarters
  std::vector<int> count(S.exact_patches.size() * 3 * static_cast<size_t>(levels), 0);
  for (const BoundLocation& l : t.locations()) {
    if (l.ptex_face < 0 || !high[static_cast<size_t>(l.ptex_face)]) continue;
    const Far::PatchTable::PatchHandle& h = S.find_patch(l.ptex_face, l.u, l.v);
    const LimitSurfaceImpl::ExactPatch* e = S.exact_of(h);
    if (!e || e->valence <= S.kShallowValence) continue;
    double a = l.u, b = l.v;
    S.patch_param(h).Normalize(a, b);
    // Distances from the extraordinary corner along the patch's two parameters.
    if (e->corner == 1 || e->corner == 2) a = 1 - a;
    if (e->corner >= 2) b = 1 - b;
    int k = 0;
    while (k < levels && a < 0.5 && b < 0.5) a *= 2, b *= 2, ++k;
    if (k == levels) continue;  // in the deepest exact patch: rooted either way
    const size_t quarter = static_cast<size_t>((a >= 0.5 ? 1 : 0) + (b >= 0.5 ? 2 : 0) - 1);
    const size_t e_index = static_cast<size_t>(e - S.exact_patches.data());
    if (++count[(e_index * static_cast<size_t>(levels) + static_cast<size_t>(k)) * 3 + quarter] >=
        kRootedBelow) {
      std::shared_ptr<const LimitSurface> deeper = S.deeper();
      return deeper ? deeper : given;
    }
  }
  return given;
}

}  // namespace

const float* CageState::quad(const LimitSurface& surface, const VertexSite& site,
                             float buf[12]) const {
  if (has_corners) return corners.data() + 12 * static_cast<size_t>(site.quad);
  ptex_quad(surface, cage, site.ptex, buf);
  return buf;
}

void DeformerState::refine(const float* cage_P, CageState& st) const {
  const PoseRefinement& R = refinement;
  const int V = surface_impl(*surface).cage_vertices;
  st.refined.resize(3 * R.steps());
  int first = 0;
  for (const int last : R.wave_end) {
    tbb::parallel_for(tbb::blocked_range<int>(first, last, 512),
                      [&](const tbb::blocked_range<int>& r) {
                        for (int k = r.begin(); k < r.end(); ++k) {
                          double acc[3] = {0, 0, 0};
                          for (int j = R.begin[static_cast<size_t>(k)];
                               j < R.begin[static_cast<size_t>(k) + 1]; ++j) {
                            const int q = R.source[static_cast<size_t>(j)];
                            const double w = R.weight[static_cast<size_t>(j)];
                            if (q < V) {
                              for (int c = 0; c < 3; ++c)
                                acc[c] += w * cage_P[3 * static_cast<size_t>(q) + c];
                            } else {
                              const double* x = &st.refined[3 * static_cast<size_t>(q - V)];
                              for (int c = 0; c < 3; ++c) acc[c] += w * x[c];
                            }
                          }
                          for (int c = 0; c < 3; ++c)
                            st.refined[3 * static_cast<size_t>(k) + c] = acc[c];
                        }
                      });
    first = last;
  }
}

void DeformerState::pose_points(const float* cage_P, CageState& st, int k0, int k1,
                                bool nested) const {
  const int grain = nested ? 1024 : std::max(1, k1 - k0);
  tbb::parallel_for(tbb::blocked_range<int>(k0, k1, grain), [&](const tbb::blocked_range<int>& r) {
    for (int k = r.begin(); k < r.end(); ++k) {
      double acc[3] = {0, 0, 0};
      for (int j = stencil_begin[k]; j < stencil_begin[k + 1]; ++j)
        for (int c = 0; c < 3; ++c) acc[c] += stencil_weight[j] * cage_P[3 * stencil_vertex[j] + c];
      for (int c = 0; c < 3; ++c) st.cp[4 * static_cast<size_t>(pose_cvs[k]) + c] = acc[c];
    }
  });
}

void DeformerState::local_points(CageState& st, int r0, int r1, bool nested) const {
  const int grain = nested ? 256 : std::max(1, r1 - r0);
  tbb::parallel_for(tbb::blocked_range<int>(r0, r1, grain), [&](const tbb::blocked_range<int>& r) {
    kern->local_points(st.cp.data(), slot_points.data(), static_cast<size_t>(r.begin()),
                       static_cast<size_t>(r.end()), st.local_cvs.data(), st.origins.data());
  });
}

void DeformerState::prepare_block(const float* cage_P, CageState& st, size_t b, bool nested) const {
  pose_points(cage_P, st, block_pose_begin[b], block_pose_begin[b + 1], nested);
  for (int k = block_result_begin[b]; k < block_result_begin[b + 1]; ++k) {
    const auto& [point, step] = refinement.result[static_cast<size_t>(k)];
    for (int c = 0; c < 3; ++c)
      st.cp[4 * static_cast<size_t>(point) + c] = st.refined[3 * static_cast<size_t>(step) + c];
  }
  local_points(st, block_regular_begin[b], block_regular_begin[b + 1], nested);
  if (st.has_corners)
    ptex_corners(*surface, quad_vertices, quad_ptex, block_quad_begin[b], block_quad_begin[b + 1],
                 cage_P, st.corners.data(), nested);
}

void DeformerState::prepare(const float* cage_P, CageState& st, bool corners,
                            bool patch_points) const {
  st.cage = cage_P;
  st.cp.resize(4 * points.size());  // (x, y, z, 0) each: the 0 from here on
  if (!refinement.result.empty()) refine(cage_P, st);
  st.has_corners = corners;
  if (corners) st.corners.resize(12 * quad_ptex.size());
  st.local_cvs.resize(64 * static_cast<size_t>(regular_count));
  st.origins.resize(3 * static_cast<size_t>(regular_count));
  if (patch_points)
    for (size_t b = 0; b < block_count(); ++b) prepare_block(cage_P, st, b);
}

Deformer::Deformer(std::shared_ptr<const BindTable> table,
                   std::shared_ptr<const LimitSurface> surface)
    : table_(std::move(table)), impl_(std::make_unique<Impl>()) {
  if (!table_) throw Error(ErrorCode::EmptyMesh, "no bind table");
  Impl& m = *impl_;
  const BindTable& t = *table_;
  m.kern = &kernel::kernel_for_this_cpu();
  if (!surface) throw Error(ErrorCode::EmptyMesh, "no limit surface");
  if (surface->options() != t.surface_options())
    throw Error(ErrorCode::TopologyMismatch,
                "the limit surface was built with other options than the binding");
  check_same_topology(t.rest_cage().topology, surface->topology());
  m.surface = surface_for(surface, t);
  if (m.surface != surface) m.given_surface = std::move(surface);
  m.build(t);
  m.uniform_t = common_value(t.translation_weights());
  m.uniform_r = common_value(t.rotation_weights());
}

Deformer::~Deformer() = default;

const char* Deformer::kernel_isa() const {
  return impl_->kern->isa;
}

DeformerStats Deformer::stats() const {
  const Impl& m = *impl_;
  DeformerStats s;
  s.bound_vertices = table_->skin_vertex_count() - m.unbound.size();
  for (const kernel::Group& g : m.groups)
    if (g.stencil >= 0) s.stencil_vertices += static_cast<size_t>(g.count);
  s.stencil_groups = m.stencil_groups.size();
  s.patches = m.patches.size();
  const LimitSurfaceImpl& S = surface_impl(*m.surface);
  for (const PatchInfo& pi : m.patches) s.rooted_patches += S.is_rooted(pi.handle) ? 1 : 0;
  s.surface_depth = S.smooth_isolation;
  s.pose_points = m.pose_cvs.size();
  s.pose_weights = m.stencil_vertex.size() + m.refinement.source.size();
  s.refined_points = m.refinement.result.size();
  s.refinement_steps = m.refinement.steps();
  s.skin_blocks = m.block_count();
  auto bytes = [](const auto& v) { return v.size() * sizeof(v[0]); };
  // Offset planes count once computed (the others' pages are never touched).
  size_t offset_bytes = 0;
  for (const auto& done : m.offsets_done)
    if (done.load(std::memory_order_acquire)) offset_bytes += bytes(m.bind_offsets) / 4;
  s.runtime_bytes =
      bytes(m.patches) + bytes(m.regular_slot) + bytes(m.slot_points) + bytes(m.quad_vertices) +
      bytes(m.pose_cvs) + bytes(m.patch_cvs) +
      (m.own_stencils.blocks.empty()
           ? 0
           : bytes(m.own_stencils.blocks[0].vertex) + bytes(m.own_stencils.blocks[0].weight)) +
      bytes(m.own_stencils.size) * 3 + bytes(m.points) + bytes(m.stencil_begin) +
      bytes(m.stencil_vertex) + bytes(m.stencil_weight) + bytes(m.refinement.begin) +
      bytes(m.refinement.source) + bytes(m.refinement.weight) + bytes(m.refinement.result) +
      bytes(m.stencil_groups) + bytes(m.support_vertex) + bytes(m.stencil_weights) +
      bytes(m.kernel_patches) + bytes(m.groups) + bytes(m.slot_vertex) + bytes(m.slot_patch) +
      bytes(m.slot_u) + bytes(m.slot_v) + bytes(m.rest) + offset_bytes + bytes(m.unbound) +
      bytes(m.limit_rule) + bytes(m.group_nondirect) + bytes(m.group_cage_newell) +
      bytes(m.block_patch_begin) + bytes(m.block_group_begin) + bytes(m.block_regular_begin) +
      bytes(m.block_pose_begin) + bytes(m.block_result_begin) + bytes(m.quad_ptex) +
      bytes(m.block_quad_begin);
  return s;
}

namespace {

/// Checks a deform's inputs, all before the first write (deformer.h states the contract), and
/// returns the skin positions it reads: the input's, or the bind-time skin.
const float* checked_skin(const DeformerState& m, const BindTable& t, const DeformInputs& in,
                          Span<float> out) {
  const size_t n = t.skin_vertex_count();
  const CageTopology& topo = t.rest_cage().topology;
  if (in.cage_positions.size != 3 * static_cast<size_t>(topo.vertex_count))
    throw make_error(ErrorCode::TopologyMismatch, "affector vertices changed from ",
                     topo.vertex_count, " to ", in.cage_positions.size / 3);
  validate_points(in.cage_positions.data, in.cage_positions.size, "affector");
  const float* skin = in.skin_positions.empty() ? t.rest_skin().data() : in.skin_positions.data;
  if (!in.skin_positions.empty()) {
    if (in.skin_positions.size != 3 * n)
      throw make_error(ErrorCode::SizeMismatch, "skin vertices changed from ", n, " to ",
                       in.skin_positions.size / 3);
    // The input is validated where it is read: everywhere when offsets are measured from it or
    // blended with it; otherwise (Surface Deform semantics at full strength) only the unbound
    // vertices it passes through.
    if (in.strength == 0.0f && out.data == skin) {
      // The identity in place reads and writes nothing.
    } else if (in.offsets == OffsetSource::Input || in.strength != 1.0f || !in.influence.empty()) {
      validate_points(skin, 3 * n, "skin");
    } else {
      for (const int32_t i : m.unbound) {
        const float* x = skin + 3 * static_cast<size_t>(i);
        // On a bad point, the full check names the first bad vertex.
        if (!(std::abs(x[0]) <= kMaxCoordinate && std::abs(x[1]) <= kMaxCoordinate &&
              std::abs(x[2]) <= kMaxCoordinate))
          validate_points(skin, 3 * n, "skin");
      }
    }
  }
  if (out.size != 3 * n)
    throw make_error(ErrorCode::SizeMismatch, "output has room for ", out.size / 3,
                     " vertices, the skin has ", n);
  rules::check_unit_weights(in.translation_weights, n, "translation weight");
  rules::check_unit_weights(in.rotation_weights, n, "rotation weight");
  rules::check_unit_weights(in.influence, n, "influence");
  for (const auto& [w, what] : {std::pair{in.uniform_translation_weight, "translation weight"},
                                std::pair{in.uniform_rotation_weight, "rotation weight"}})
    if (w && !rules::is_unit_weight(*w))
      throw make_error(ErrorCode::OutOfRange, "uniform ", what, " is outside [0, 1]");
  if (!rules::is_unit_weight(in.strength))
    throw Error(ErrorCode::OutOfRange, "strength is outside [0, 1]");

  return skin;
}

}  // namespace

void Deformer::deform(const DeformInputs& in, Span<float> out) const {
  const Impl& m = *impl_;
  const BindTable& t = *table_;
  const size_t n = t.skin_vertex_count();
  const float* skin = checked_skin(m, t, in, out);

  if (in.strength == 0.0f) {  // the identity (a rigger animating the modifier off): no work
    if (out.data != skin) std::memmove(out.data, skin, 3 * n * sizeof(float));
    return;
  }

  kernel::Inputs k;
  k.skin = skin;
  k.offset_src = in.offsets == OffsetSource::Bind ? t.rest_skin().data() : skin;
  k.offsets_from_bind = k.offset_src == t.rest_skin().data();
  // Per vertex: the caller's arrays, else one uniform value (the caller's, or the table's where
  // all its vertices share one), else the table's arrays.
  const std::optional<float> uniform_t =
      in.uniform_translation_weight ? in.uniform_translation_weight : m.uniform_t;
  const std::optional<float> uniform_r =
      in.uniform_rotation_weight ? in.uniform_rotation_weight : m.uniform_r;
  k.translation = !in.translation_weights.empty() ? in.translation_weights.data
                  : uniform_t                     ? nullptr
                                                  : t.translation_weights().data();
  k.rotation = !in.rotation_weights.empty() ? in.rotation_weights.data
               : uniform_r                  ? nullptr
                                            : t.rotation_weights().data();
  k.uniform_translation = uniform_t.value_or(0.0f);
  k.uniform_rotation = uniform_r.value_or(0.0f);
  k.influence = in.influence.empty() ? nullptr : in.influence.data;
  k.strength = in.strength;
  k.out = out.data;

  // The offsets this deform reads: its pure frame type's, or all four.
  if (k.offsets_from_bind) {
    const bool arrays = k.translation != nullptr || k.rotation != nullptr;
    const int pure = arrays ? -1 : pure_frame(k.uniform_translation, k.uniform_rotation);
    if (pure >= 0) {
      m.ensure_offsets(pure);
    } else {
      for (int frame = 0; frame < 4; ++frame) m.ensure_offsets(frame);
    }
  }

  // Per-frame state proportional to the cage, not the skin, in reused buffers.
  struct Lent {
    explicit Lent(const DeformerState& owner) : m(owner), st(owner.borrow_state()) {}
    Lent(const Lent&) = delete;
    Lent& operator=(const Lent&) = delete;
    ~Lent() { m.return_state(st); }
    const DeformerState& m;
    std::unique_ptr<CageState> st;
  } lent(m);
  CageState& st = *lent.st;
  // A pose whose every vertex takes LIMIT reads no cage sub-quad in the kernel.
  const bool limit_only = k.translation == nullptr && k.rotation == nullptr &&
                          k.uniform_translation == 0.0f && k.uniform_rotation == 0.0f;
  m.prepare(in.cage_positions.data, st, !limit_only, /*patch_points=*/false);
  const kernel::Pose pose{st.local_cvs.data(), st.origins.data(),
                          st.has_corners ? st.corners.data() : nullptr, in.cage_positions.data};
  const kernel::Layout L = m.layout();

  constexpr size_t kChunk = 64;  // groups per kernel call: the deferred slots fit on the stack
  // Split in pairs of groups, which a kernel may run together (kernel::DeformFn).
  // Block by block (DeformerState::find_patches): its patch points, then its groups, in
  // pairs of groups (a block's groups start at an even index).
  // With no more threads than blocks, each block runs on one thread alone: a thread done early
  // that took groups of the other's block would read its patch points and write its output lines,
  // which the owner then wins back from its cache in the next pose (on two threads, a block
  // whose groups were taken computed its patch points up to 4 times slower: the UV sphere at 40k,
  // 230 against 180 us per frame). The blocks' ends balance their work instead (find_patches).
  // More threads than blocks share each block's groups.
  const bool nested = tbb::this_task_arena::max_concurrency() > static_cast<int>(m.block_count());
  tbb::parallel_for(
      tbb::blocked_range<size_t>(0, m.block_count(), 1),
      [&](const tbb::blocked_range<size_t>& blocks) {
        for (size_t b = blocks.begin(); b < blocks.end(); ++b) {
          m.prepare_block(in.cage_positions.data, st, b, nested);
          const size_t first = m.block_group_begin[b], group_end = m.block_group_begin[b + 1];
          const size_t pairs = (group_end + 1) / 2 - first / 2;
          tbb::parallel_for(
              tbb::blocked_range<size_t>(first / 2, (group_end + 1) / 2,
                                         nested ? kChunk / 2 : std::max<size_t>(1, pairs)),
              [&](const tbb::blocked_range<size_t>& r) {
                int32_t deferred[kChunk * kernel::kLanes];
                const size_t end = std::min(group_end, 2 * r.end());
                for (size_t g0 = 2 * r.begin(); g0 < end; g0 += kChunk) {
                  const size_t g1 = std::min(end, g0 + kChunk);
                  const size_t nd = m.kern->deform(L, pose, k, g0, g1, deferred);
                  for (size_t j = 0; j < nd; ++j)
                    deform_slot(m, st, k, static_cast<size_t>(deferred[j]));
                }
              });
        }
      });
  if (out.data != skin)
    for (const int32_t i : m.unbound)
      std::memcpy(out.data + 3 * static_cast<size_t>(i), skin + 3 * static_cast<size_t>(i),
                  3 * sizeof(float));
}

}  // namespace ptf
