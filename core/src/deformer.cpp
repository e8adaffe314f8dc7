// The deformer: per skin vertex, the limit frame (a specialised bicubic B-spline evaluation for
// regular patches, OpenSubdiv's generic basis for Gregory end caps), the cage frame (bilinear on
// the ptex sub-quad), the weighted mix and the rest-frame offset (deformer.h has the formula).
//
// Skin vertices are laid out by patch in groups of kernel::kLanes (deform_kernel.h); the
// vectorised kernel deforms a group of a regular patch at once and hands back the vertices it
// cannot finish (fractional rotation weights, degenerate derivatives, Gregory patches), which the
// scalar code below deforms one by one with the same rules.
#include "ptframes/deformer.h"

#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_reduce.h>
#if defined(__SSE__)
#include <xmmintrin.h>
#endif

#include <algorithm>
#include <cmath>
#include <cstring>
#include <memory>
#include <mutex>
#include <string>

#include "deform_kernel.h"
#include "limit_surface_impl.h"
#include "ptframes/error.h"
#include "vec.h"

namespace ptf {
namespace {

/// Four floats in one SSE register (GCC/Clang vector extension: portable, no intrinsics).
typedef float v4sf __attribute__((vector_size(16)));
/// The same, loadable from any float address (std::vector only guarantees 16-byte alignment by
/// the allocator, which is not a language guarantee).
typedef float v4sf_unaligned __attribute__((vector_size(16), aligned(4)));

using detail::matrix_from_quat;
using detail::quat_from_matrix;
using detail::quat_nlerp;

/// Per-patch data the kernel needs, flattened out of Far::PatchTable.
struct PatchInfo {
  Far::PatchTable::PatchHandle handle;
  int cv_offset = 0;        ///< into the patch table's control vertex table
  int compact_offset = 0;   ///< into DeformerState::patch_cvs
  bool pose_points = true;  ///< its points are computed every pose (else its vertices are in
                            ///< stencil groups)
  int ncv = 0;              ///< control vertices of the patch (16 regular, 20 Gregory)
  bool regular = false;     ///< bicubic B-spline (16 CVs): the specialised path
  uint8_t boundary = 0;     ///< PatchParam boundary mask (phantom rows folded into the basis)
  float u0 = 0, v0 = 0;     ///< patch origin in ptex parameters
  float scale = 1;          ///< patch parameter per ptex parameter (2^(depth - nonquad))
  int ptex = -1;            ///< the ptex face the patch lies in
};

/// Per bound vertex: where to evaluate.
struct VertexSite {
  int patch = -1;  ///< index into PatchInfo, -1 unbound
  int ptex = -1;
  float u = 0, v = 0;
};

/// Rest frames of a vertex (unit quaternions w,x,y,z and origins).
struct RestFrames {
  float ql[4], xl[3];  ///< limit
  float qc[4], xc[3];  ///< cage
};

/// Uniform cubic B-spline basis and derivative at s, with the phantom point of a boundary folded
/// in (OpenSubdiv's boundary rule for regular patches: P_-1 = 2 P_0 - P_1), `lo`/`hi` telling which
/// end is a boundary.
inline void bspline_basis(float s, bool lo, bool hi, v4sf& B, v4sf& D) {
  // Power-basis coefficients (1, s, s^2, s^3) of the four basis functions, evaluated by Horner.
  const v4sf k0 = {1.0f / 6, 4.0f / 6, 1.0f / 6, 0.0f}, k1 = {-0.5f, 0.0f, 0.5f, 0.0f};
  const v4sf k2 = {0.5f, -1.0f, 0.5f, 0.0f}, k3 = {-1.0f / 6, 0.5f, -0.5f, 1.0f / 6};
  B = k0 + s * (k1 + s * (k2 + s * k3));
  D = k1 + s * (2.0f * k2 + s * (3.0f * k3));
  for (v4sf* w : {&B, &D}) {
    if (lo) (*w)[1] += 2.0f * (*w)[0], (*w)[2] -= (*w)[0], (*w)[0] = 0.0f;
    if (hi) (*w)[2] += 2.0f * (*w)[3], (*w)[1] -= (*w)[3], (*w)[3] = 0.0f;
  }
}

/// sin^2 of the angle between Du and Dv below which they define no plane (frame.h's rule).
constexpr float kMinSin2 = 1e-10f;
/// The same at the rest pose, where a vertex's limit rule is chosen: 100x larger, so that a rigid
/// motion of the cage (which changes the angle only by rounding) never crosses kMinSin2.
constexpr float kRestMinSin2 = 1e-8f;

inline bool rotation_from_derivatives_f(const float Du[3], const float Dv[3], float R[3][3],
                                        float min_sin2 = kMinSin2) {
  // N = Du x Dv is orthogonal to Du, so the tangent is Du itself (projecting it off N, as
  // frame.h states the rule, changes nothing): two independent square roots, no dependency chain.
  float N[3];
  detail::cross3(Du, Dv, N);
  const float lu2 = detail::dot3(Du, Du), lv2 = detail::dot3(Dv, Dv), ln2 = detail::dot3(N, N);
  if (!(lu2 > 1e-30f) || !(lv2 > 1e-30f) || !(ln2 > min_sin2 * lu2 * lv2)) return false;
#if defined(__SSE__)
  // Both reciprocal square roots in one sqrtps + divps: IEEE-exact like the scalar code (so
  // results match on every CPU), half the latency.
  alignas(16) float inv[4];
  _mm_store_ps(inv, _mm_div_ps(_mm_set1_ps(1.0f), _mm_sqrt_ps(_mm_setr_ps(ln2, lu2, 1.0f, 1.0f))));
  const float inv_n = inv[0], inv_t = inv[1];
#else
  const float inv_n = 1.0f / std::sqrt(ln2), inv_t = 1.0f / std::sqrt(lu2);
#endif
  const float n[3] = {N[0] * inv_n, N[1] * inv_n, N[2] * inv_n};
  const float t[3] = {Du[0] * inv_t, Du[1] * inv_t, Du[2] * inv_t};
  float B[3];
  detail::cross3(n, t, B);
  for (int r = 0; r < 3; ++r) {
    R[r][0] = t[r];
    R[r][1] = B[r];
    R[r][2] = n[r];
  }
  return true;
}

void check_unit_weights(Span<const float> w, size_t n, const char* what) {
  if (w.empty()) return;
  if (w.size != n)
    throw Error(ErrorCode::SizeMismatch, std::string(what) + " has " + std::to_string(w.size) +
                                             " values for " + std::to_string(n) + " skin vertices");
  // A branch-free (vectorised, parallel) pass first; NaN fails both comparisons.
  const bool all_ok = tbb::parallel_reduce(
      tbb::blocked_range<size_t>(0, n, 1 << 16), true,
      [&](const tbb::blocked_range<size_t>& r, bool ok) {
        for (size_t i = r.begin(); i < r.end(); ++i) {
          ok &= w[i] >= 0.0f;
          ok &= w[i] <= 1.0f;
        }
        return ok;
      },
      [](bool a, bool b) { return a && b; });
  if (all_ok) return;
  for (size_t i = 0; i < n; ++i)
    if (!(w[i] >= 0.0f && w[i] <= 1.0f))
      throw Error(ErrorCode::OutOfRange, std::string(what) + " of skin vertex " +
                                             std::to_string(i) + " is outside [0, 1]");
}

}  // namespace

/// Everything deform needs from one cage pose, computed once per pose (cost proportional to the
/// cage, not the skin).
struct CageState {
  const float* cage = nullptr;  ///< #V*3 the pose's cage positions (the caller's, while in use)
  std::vector<double> cp;       ///< the patches' points (DeformerState::patch_cvs numbering; only
                                ///< those of pose_cvs are computed)
  std::vector<float> corners;   ///< #ptex*12 cage sub-quad corners
  /// Per regular patch in use: its 16 control points relative to the patch's first one, in float.
  /// Patches deep in an isolated region span 2^-8 of a face; relative coordinates keep their
  /// derivatives exact in float where absolute ones would not.
  std::vector<float> local_cvs;  ///< #regular*64: 16 points as (x, y, z, 0), one SIMD lane each
  std::vector<float> origins;    ///< #regular*3
};

/// The runtime cache of a Deformer (its Impl).
struct DeformerState {
  std::shared_ptr<const LimitSurface> surface;
  std::vector<PatchInfo> patches;
  std::vector<int> regular_slot;  ///< per PatchInfo: index of its block in CageState::local_cvs, -1
  int regular_count = 0;
  /// The control points of the patches that hold a bound vertex (isolating many extraordinary
  /// vertices to depth 8 creates far more than a skin ever touches), numbered compactly.
  std::vector<int> patch_cvs;  ///< per patch (PatchInfo::compact_offset), compact points
  /// Their stencils: factorized for these points alone (own_stencils, per compact point), or, when
  /// the skin reads a large part of the surface, the surface's own table of every point, shared by
  /// the deformers of one affector (shared_stencils, by control point index).
  ControlStencils own_stencils;
  const ControlStencils* shared_stencils = nullptr;
  std::vector<int> points;  ///< compact point -> control point index
  ControlStencils::Stencil point_stencil(int compact) const {
    return shared_stencils ? (*shared_stencils)[points[static_cast<size_t>(compact)]]
                           : own_stencils[compact];
  }
  /// Of those, the points computed per pose (those of patches with pose_points), and their
  /// stencils copied contiguously in that order so a pose streams through them.
  std::vector<int> pose_cvs;        ///< compact points
  std::vector<int> stencil_begin;   ///< #pose_cvs+1
  std::vector<int> stencil_vertex;  ///< cage vertex per weight
  std::vector<double> stencil_weight;

  /// Vertices of patches too sparsely used to pay for their control points every pose (deep
  /// patches around extraordinary vertices and along semi-sharp creases, Gregory patches) carry
  /// their limit position and derivatives as weights over cage vertices instead, in groups of one
  /// ptex face (kernel::StencilGroup).
  std::vector<kernel::StencilGroup> stencil_groups;
  std::vector<int32_t> support_vertex;
  std::vector<float> stencil_weights;

  /// Bound skin vertices in slots: sorted by patch, kernel::kLanes slots per group, padding slots
  /// copying a valid one of their group so that every lane computes finite values.
  const kernel::Kernel* kern = nullptr;
  std::vector<kernel::Patch> kernel_patches;  ///< per PatchInfo
  std::vector<kernel::Group> groups;
  std::vector<int32_t> slot_vertex;   ///< #slots skin vertex
  std::vector<int32_t> slot_patch;    ///< #slots patch (index into patches)
  std::vector<float> slot_u, slot_v;  ///< #slots ptex parameters
  std::vector<float> rest;            ///< kernel::kRestPlanes planes of #slots floats
  std::vector<float> bind_offsets;    ///< kernel::kOffsetPlanes planes of #slots floats
  std::vector<int32_t> unbound;       ///< skin vertices without a binding (passed through)
  /// Per slot, where its limit rotation comes from (LimitRule), chosen at the rest pose.
  std::vector<uint8_t> limit_rule;
  /// Per group, the lanes whose limit rule is not kDirect (bit l: lane l): the kernel defers them.
  std::vector<uint8_t> group_nondirect;

  size_t slot_count() const { return slot_vertex.size(); }
  VertexSite site(size_t slot) const {
    const int patch = slot_patch[slot];
    return {patch, patches[static_cast<size_t>(patch)].ptex, slot_u[slot], slot_v[slot]};
  }
  RestFrames rest_frames(size_t slot) const {
    RestFrames rf;
    const size_t S = slot_count();
    for (int k = 0; k < 4; ++k) {
      rf.ql[k] = rest[(kernel::kQl + k) * S + slot];
      rf.qc[k] = rest[(kernel::kQc + k) * S + slot];
    }
    for (int k = 0; k < 3; ++k) {
      rf.xl[k] = rest[(kernel::kXl + k) * S + slot];
      rf.xc[k] = rest[(kernel::kXc + k) * S + slot];
    }
    return rf;
  }
  void set_rest_frames(size_t slot, const RestFrames& rf) {
    const size_t S = slot_count();
    for (int k = 0; k < 4; ++k) {
      rest[(kernel::kQl + k) * S + slot] = rf.ql[k];
      rest[(kernel::kQc + k) * S + slot] = rf.qc[k];
    }
    for (int k = 0; k < 3; ++k) {
      rest[(kernel::kXl + k) * S + slot] = rf.xl[k];
      rest[(kernel::kXc + k) * S + slot] = rf.xc[k];
    }
  }
  kernel::Layout layout() const {
    return {groups.data(),         kernel_patches.data(), slot_vertex.data(),
            slot_patch.data(),     slot_u.data(),         slot_v.data(),
            rest.data(),           bind_offsets.data(),   slot_count(),
            stencil_groups.data(), support_vertex.data(), stencil_weights.data(),
            group_nondirect.data()};
  }

  void prepare(const float* cage_P, CageState& st) const;

  /// The last pose's state, lent to the next deform: its buffers are reused instead of
  /// allocated, faulted in and zeroed every frame (for a cage with many extraordinary vertices
  /// that is tens of MB and a third of the frame). A deform that finds it lent (a concurrent
  /// one) builds its own.
  mutable std::mutex spare_mutex;
  mutable std::unique_ptr<CageState> spare_state;
  std::unique_ptr<CageState> borrow_state() const {
    std::unique_lock<std::mutex> lock(spare_mutex, std::try_to_lock);
    if (lock.owns_lock() && spare_state) return std::move(spare_state);
    return std::make_unique<CageState>();
  }
  void return_state(std::unique_ptr<CageState> st) const {
    std::lock_guard<std::mutex> lock(spare_mutex);
    if (!spare_state) spare_state = std::move(st);
  }
  void build_slots(const BindTable& t, const std::vector<int>& vertex_patch,
                   const std::vector<char>& patch_in_stencils);
  void build_stencil_weights();
  void build_rest_frames(const float* rest_cage, const float* rest_skin);

  /// Limit position and first derivatives at a site.
  /// exact: in double from the patch's points even on a regular patch (the fallback rules, where
  /// derivatives nearly vanish and the float tensor product would cancel).
  __attribute__((always_inline)) void eval_limit(const VertexSite& site, const CageState& st,
                                                 float P[3], float Du[3], float Dv[3],
                                                 bool exact = false) const {
    const PatchInfo& pi = patches[site.patch];
    const int slot = regular_slot[site.patch];
    if (slot >= 0 && !exact) {
      const float s = std::clamp(site.u * pi.scale - pi.u0, 0.0f, 1.0f);
      const float t = std::clamp(site.v * pi.scale - pi.v0, 0.0f, 1.0f);
      v4sf Bs, Ds, Bt, Dt;
      bspline_basis(s, pi.boundary & 8, pi.boundary & 2, Bs, Ds);
      bspline_basis(t, pi.boundary & 1, pi.boundary & 4, Bt, Dt);
      // Tensor product, one control point per 4-float vector (SSE on any x86-64).
      const v4sf_unaligned* x =
          reinterpret_cast<const v4sf_unaligned*>(&st.local_cvs[64 * static_cast<size_t>(slot)]);
      v4sf p = {0, 0, 0, 0}, du = p, dv = p;
      for (int i = 0; i < 4; ++i, x += 4) {
        const v4sf rp = Bs[0] * x[0] + Bs[1] * x[1] + Bs[2] * x[2] + Bs[3] * x[3];
        const v4sf rd = Ds[0] * x[0] + Ds[1] * x[1] + Ds[2] * x[2] + Ds[3] * x[3];
        p += Bt[i] * rp;
        du += Bt[i] * rd;
        dv += Dt[i] * rp;
      }
      const float* o = &st.origins[3 * static_cast<size_t>(slot)];
      for (int c = 0; c < 3; ++c) {
        P[c] = o[c] + p[c];
        Du[c] = du[c] * pi.scale;
        Dv[c] = dv[c] * pi.scale;
      }
      return;
    }
    double wP[20], wDu[20], wDv[20];
    surface_impl(*surface).patches->EvaluateBasis(pi.handle, double(site.u), double(site.v), wP,
                                                  wDu, wDv);
    const int ncv = surface_impl(*surface)
                        .patches->GetPatchArrayDescriptor(pi.handle.arrayIndex)
                        .GetNumControlVertices();
    const double corr = LimitSurfaceImpl::derivative_correction(
        surface_impl(*surface).patches->GetPatchParam(pi.handle));
    // A patch of the stencil groups has no points in the pose state: this path only runs for its
    // vertices when the kernel defers them (degenerate frames, fractional rotation weights), so its
    // points are computed here from the surface's stencils.
    double own[20 * 3];
    const int* cvs = &patch_cvs[static_cast<size_t>(pi.compact_offset)];
    if (!pi.pose_points) {
      for (int k = 0; k < ncv; ++k) {
        const ControlStencils::Stencil cs = point_stencil(cvs[k]);
        double a[3] = {0, 0, 0};
        for (int e = 0; e < cs.size; ++e)
          for (int c = 0; c < 3; ++c) a[c] += cs.weight[e] * double(st.cage[3 * cs.vertex[e] + c]);
        for (int c = 0; c < 3; ++c) own[3 * k + c] = a[c];
      }
    }
    double p[3] = {0, 0, 0}, du[3] = {0, 0, 0}, dv[3] = {0, 0, 0};
    for (int k = 0; k < ncv; ++k) {
      const double* x = pi.pose_points ? st.cp.data() + 3 * static_cast<size_t>(cvs[k])
                                       : own + 3 * static_cast<size_t>(k);
      for (int c = 0; c < 3; ++c) {
        p[c] += wP[k] * x[c];
        du[c] += wDu[k] * x[c];
        dv[c] += wDv[k] * x[c];
      }
    }
    for (int c = 0; c < 3; ++c) {
      P[c] = float(p[c]);
      Du[c] = float(du[c] * corr);
      Dv[c] = float(dv[c] * corr);
    }
  }
};

struct Deformer::Impl : DeformerState {};

namespace {
/// Bilinear point and derivatives on a ptex sub-quad given as 12 floats.
inline void eval_cage(const float* q, float u, float v, float C[3], float Cu[3], float Cv[3]) {
  for (int c = 0; c < 3; ++c) {
    const float a = q[c], b = q[3 + c], d = q[6 + c], e = q[9 + c];  // corners 0,1,2,3
    C[c] = (1 - u) * (1 - v) * a + u * (1 - v) * b + u * v * d + (1 - u) * v * e;
    Cu[c] = (1 - v) * (b - a) + v * (d - e);
    Cv[c] = (1 - u) * (e - a) + u * (d - b);
  }
}

/// eval_cage's point alone (same arithmetic, so the same result).
inline void cage_point(const float* q, float u, float v, float C[3]) {
  for (int c = 0; c < 3; ++c)
    C[c] = (1 - u) * (1 - v) * q[c] + u * (1 - v) * q[3 + c] + u * v * q[6 + c] +
           (1 - u) * v * q[9 + c];
}

/// Sub-quad Newell normal fallback for a cage frame whose bilinear derivatives degenerate.
inline bool cage_rotation_fallback(const float* q, float R[3][3]) {
  double corners[4][3], fallback[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  for (int k = 0; k < 4; ++k)
    for (int c = 0; c < 3; ++c) corners[k][c] = q[3 * k + c];
  SurfaceSample s{};
  Frame f;
  const bool ok = cage_frame(s, corners, fallback, f);  // f.R = identity when !ok
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R[r][c] = float(f.R[r][c]);
  return ok;
}

void ptex_corners(const LimitSurface& surface, const float* cage_P, std::vector<float>& out) {
  const int n = surface.ptex_face_count();
  out.resize(static_cast<size_t>(n) * 12);
  tbb::parallel_for(tbb::blocked_range<int>(0, n, 1024), [&](const tbb::blocked_range<int>& r) {
    double q[4][3];
    for (int p = r.begin(); p < r.end(); ++p) {
      surface.cage_quad_corners(cage_P, p, q);
      for (int k = 0; k < 4; ++k)
        for (int c = 0; c < 3; ++c)
          out[12 * static_cast<size_t>(p) + 3 * static_cast<size_t>(k) + c] = float(q[k][c]);
    }
  });
}

/// Frames of one vertex on one cage state (limit and cage, with the fallbacks of frame.h).
struct VertexFrames {
  float Rl[3][3], xl[3];
  float Rc[3][3], xc[3];
};

/// Where a vertex's limit rotation comes from. Vanishing or parallel derivatives (an
/// extraordinary vertex, an infinitely sharp corner, a surface folding back on itself) are
/// evaluated nearer the ptex face centre, 1e-4 then 1e-2 of the way; where the centre lies on the
/// same fold (a face that folds along a diagonal, as faces with a repeated vertex do), at fixed
/// points of the vertex's patch (the centres of its four quarters); only then is the cage frame
/// used (frame.h's rule). Everything is evaluated on the vertex's own patch, so that only this
/// deformer's points are needed. The rule is chosen once, at the rest pose, with a margin
/// (kRestMinSin2): a pose uses the vertex's rule, so a rigid motion of the cage moves its frame
/// rigidly; only a pose where that rule degenerates too (kMinSin2) goes further down the list.
enum LimitRule : uint8_t {
  kDirect = 0,
  kNearer4 = 1,
  kNearer2 = 2,
  kQuarter0 = 3,  ///< kQuarter0 + k: the centre of quarter k of the patch (k in 0..3)
  kCageRotation = kQuarter0 + 4,
};

/// The limit rotation of `site` by rule `rule` (kDirect .. kCageRotation - 1); false where it
/// defines no plane at the given threshold. Du, Dv: the site's own derivatives (kDirect).
inline bool limit_rotation_by(const DeformerState& m, const VertexSite& site, const CageState& st,
                              const float Du[3], const float Dv[3], int rule, float min_sin2,
                              float R[3][3]) {
  if (rule == kDirect) return rotation_from_derivatives_f(Du, Dv, R, min_sin2);
  const PatchInfo& pi = m.patches[site.patch];
  const float lo_u = pi.u0 / pi.scale, hi_u = (pi.u0 + 1) / pi.scale;
  const float lo_v = pi.v0 / pi.scale, hi_v = (pi.v0 + 1) / pi.scale;
  VertexSite near = site;
  if (rule >= kQuarter0) {
    const int k = rule - kQuarter0;
    near.u = lo_u + (hi_u - lo_u) * (k & 1 ? 0.75f : 0.25f);
    near.v = lo_v + (hi_v - lo_v) * (k & 2 ? 0.75f : 0.25f);
  } else {
    const float towards_centre = rule == kNearer4 ? 1e-4f : 1e-2f;
    near.u = std::clamp(site.u + (0.5f - site.u) * towards_centre, lo_u, hi_u);
    near.v = std::clamp(site.v + (0.5f - site.v) * towards_centre, lo_v, hi_v);
  }
  float P2[3], Du2[3], Dv2[3];
  m.eval_limit(near, st, P2, Du2, Dv2, /*exact=*/true);
  return rotation_from_derivatives_f(Du2, Dv2, R, min_sin2);
}

/// The rule of a vertex, from the rest pose: the first that defines a plane with the rest margin.
inline uint8_t choose_limit_rule(const DeformerState& m, const VertexSite& site,
                                 const CageState& rest) {
  float P[3], Du[3], Dv[3], R[3][3];
  m.eval_limit(site, rest, P, Du, Dv);
  for (int rule = kDirect; rule < kCageRotation; ++rule)
    if (limit_rotation_by(m, site, rest, Du, Dv, rule, kRestMinSin2, R))
      return static_cast<uint8_t>(rule);
  return kCageRotation;
}

inline void vertex_frames(const DeformerState& m, const VertexSite& site, const CageState& st,
                          int rule, VertexFrames& f) {
  const float* corners = st.corners.data();
  float Du[3], Dv[3], Cu[3], Cv[3];
  m.eval_limit(site, st, f.xl, Du, Dv);
  eval_cage(corners + 12 * static_cast<size_t>(site.ptex), site.u, site.v, f.xc, Cu, Cv);
  const bool cage_ok = rotation_from_derivatives_f(Cu, Cv, f.Rc) ||
                       cage_rotation_fallback(corners + 12 * static_cast<size_t>(site.ptex), f.Rc);
  bool limit_ok = false;
  for (int r = rule; r < kCageRotation && !limit_ok; ++r)
    limit_ok = limit_rotation_by(m, site, st, Du, Dv, r, kMinSin2, f.Rl);
  if (!limit_ok && cage_ok) {
    std::memcpy(f.Rl, f.Rc, sizeof f.Rl);
    limit_ok = true;
  }
  if (!cage_ok) std::memcpy(f.Rc, f.Rl, sizeof f.Rc);
  if (!limit_ok && !cage_ok) {  // nothing defines a plane here: keep the axes, follow the point
    const float I[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    std::memcpy(f.Rl, I, sizeof I);
    std::memcpy(f.Rc, I, sizeof I);
  }
}
/// The frames a vertex with weights (t, r) needs, skipping what the weights do not use: LIMIT and
/// POLY_TRANSLATION (r = 0) need no cage rotation, POLY (r = t = 1) no limit evaluation. Whenever
/// a skipped part could matter (a degenerate rotation that falls back to the other frame) this
/// defers to vertex_frames, so the result is always the one vertex_frames gives.
inline void vertex_frames_for(const DeformerState& m, const VertexSite& site, const CageState& st,
                              int rule, float t, float r, VertexFrames& f) {
  const float* q = st.corners.data() + 12 * static_cast<size_t>(site.ptex);
  if (r == 0.0f && rule == kDirect) {
    float Du[3], Dv[3];
    m.eval_limit(site, st, f.xl, Du, Dv);
    if (rotation_from_derivatives_f(Du, Dv, f.Rl)) {
      if (t > 0.0f) {
        cage_point(q, site.u, site.v, f.xc);
      } else {
        std::memcpy(f.xc, f.xl, sizeof f.xc);
      }
      return;
    }
  } else if (r == 1.0f && t == 1.0f) {
    float Cu[3], Cv[3];
    eval_cage(q, site.u, site.v, f.xc, Cu, Cv);
    if (rotation_from_derivatives_f(Cu, Cv, f.Rc)) {
      std::memcpy(f.xl, f.xc, sizeof f.xl);
      return;
    }
  }
  vertex_frames(m, site, st, rule, f);
}

}  // namespace

void DeformerState::prepare(const float* cage_P, CageState& st) const {
  st.cage = cage_P;
  const int nused = static_cast<int>(pose_cvs.size());
  st.cp.resize(3 * points.size());
  tbb::parallel_for(tbb::blocked_range<int>(0, nused, 1024), [&](const tbb::blocked_range<int>& r) {
    for (int k = r.begin(); k < r.end(); ++k) {
      double acc[3] = {0, 0, 0};
      for (int j = stencil_begin[k]; j < stencil_begin[k + 1]; ++j)
        for (int c = 0; c < 3; ++c) acc[c] += stencil_weight[j] * cage_P[3 * stencil_vertex[j] + c];
      for (int c = 0; c < 3; ++c) st.cp[3 * static_cast<size_t>(pose_cvs[k]) + c] = acc[c];
    }
  });
  ptex_corners(*surface, cage_P, st.corners);
  st.local_cvs.resize(64 * static_cast<size_t>(regular_count));
  st.origins.resize(3 * static_cast<size_t>(regular_count));
  const int n = static_cast<int>(patches.size());
  tbb::parallel_for(tbb::blocked_range<int>(0, n, 256), [&](const tbb::blocked_range<int>& r) {
    for (int k = r.begin(); k < r.end(); ++k) {
      const int slot = regular_slot[k];
      if (slot < 0) continue;
      const int* cvs = &patch_cvs[patches[k].compact_offset];
      const double* o = &st.cp[3 * static_cast<size_t>(cvs[0])];
      for (int c = 0; c < 3; ++c) st.origins[3 * static_cast<size_t>(slot) + c] = float(o[c]);
      float* dst = &st.local_cvs[64 * static_cast<size_t>(slot)];
      for (int j = 0; j < 16; ++j) {
        for (int c = 0; c < 3; ++c)
          dst[4 * j + c] = float(st.cp[3 * static_cast<size_t>(cvs[j]) + c] - o[c]);
        dst[4 * j + 3] = 0.0f;
      }
    }
  });
}

void DeformerState::build_slots(const BindTable& t, const std::vector<int>& vertex_patch,
                                const std::vector<char>& patch_in_stencils) {
  // Counting sort of the bound vertices by patch (stable: skin order within a patch), then
  // kLanes slots per group; vertices of stencil patches are grouped by ptex face afterwards.
  const size_t n = vertex_patch.size(), np = patches.size();
  std::vector<size_t> first(np + 1, 0);
  for (size_t i = 0; i < n; ++i)
    if (vertex_patch[i] >= 0) ++first[static_cast<size_t>(vertex_patch[i]) + 1];
  for (size_t p = 0; p < np; ++p) first[p + 1] += first[p];
  std::vector<int32_t> sorted(first[np]);
  {
    std::vector<size_t> next(first.begin(), first.end() - 1);
    for (size_t i = 0; i < n; ++i) {
      if (vertex_patch[i] < 0)
        unbound.push_back(static_cast<int32_t>(i));
      else
        sorted[next[static_cast<size_t>(vertex_patch[i])]++] = static_cast<int32_t>(i);
    }
  }
  // Groups of one patch, full where the patch has the vertices; a remainder of fewer than
  // kMixedBelow vertices (all of a patch on a sparse skin or a deep isolated patch) goes into mixed
  // groups in patch order instead, whose lanes gather their own control points: a mixed lane costs
  // about what a third of a one-patch group does (measured), so this keeps every group at least
  // that full.
  constexpr size_t kMixedBelow = 3;
  std::vector<int32_t> rest_of_patches;
  auto add_group = [&](int patch, const int32_t* members, int count, int stencil = -1) {
    groups.push_back({patch, count, stencil});
    for (int l = 0; l < kernel::kLanes; ++l) {
      const int32_t i = members[l < count ? l : 0];
      const BoundLocation& loc = t.locations()[static_cast<size_t>(i)];
      slot_vertex.push_back(i);
      slot_patch.push_back(vertex_patch[static_cast<size_t>(i)]);
      slot_u.push_back(loc.u);
      slot_v.push_back(loc.v);
    }
  };
  std::vector<int32_t> in_stencils;  // by patch; sorted by ptex face below
  for (size_t p = 0; p < np; ++p) {
    size_t b = first[p];
    if (patch_in_stencils[p]) {
      in_stencils.insert(in_stencils.end(), sorted.begin() + static_cast<std::ptrdiff_t>(b),
                         sorted.begin() + static_cast<std::ptrdiff_t>(first[p + 1]));
      continue;
    }
    for (; b + kernel::kLanes <= first[p + 1]; b += kernel::kLanes)
      add_group(static_cast<int>(p), &sorted[b], kernel::kLanes);
    if (first[p + 1] - b >= kMixedBelow)
      add_group(static_cast<int>(p), &sorted[b], static_cast<int>(first[p + 1] - b));
    else
      rest_of_patches.insert(rest_of_patches.end(), sorted.begin() + static_cast<std::ptrdiff_t>(b),
                             sorted.begin() + static_cast<std::ptrdiff_t>(first[p + 1]));
  }
  for (size_t b = 0; b < rest_of_patches.size(); b += kernel::kLanes)
    add_group(-1, &rest_of_patches[b],
              static_cast<int>(std::min<size_t>(kernel::kLanes, rest_of_patches.size() - b)));
  // Stencil groups: one ptex face each (its cage sub-quad and most of the support are shared),
  // skin order within a face.
  std::stable_sort(in_stencils.begin(), in_stencils.end(), [&](int32_t a, int32_t b) {
    return t.locations()[static_cast<size_t>(a)].ptex_face <
           t.locations()[static_cast<size_t>(b)].ptex_face;
  });
  for (size_t b = 0; b < in_stencils.size();) {
    const int ptex = t.locations()[static_cast<size_t>(in_stencils[b])].ptex_face;
    size_t e = b;
    while (e < in_stencils.size() && e - b < kernel::kLanes &&
           t.locations()[static_cast<size_t>(in_stencils[e])].ptex_face == ptex)
      ++e;
    kernel::StencilGroup sg;
    sg.ptex = ptex;
    add_group(-1, &in_stencils[b], static_cast<int>(e - b),
              static_cast<int>(stencil_groups.size()));
    stencil_groups.push_back(sg);
    b = e;
  }
  const size_t nslots = slot_vertex.size();
  rest.resize(kernel::kRestPlanes * nslots);
  bind_offsets.resize(kernel::kOffsetPlanes * nslots);
}

namespace {

/// Local numbering of the cage vertices one group touches (a stamp per cage vertex says whether
/// it is numbered in the current group), so that nothing is cleared or sorted per vertex.
struct SupportScratch {
  std::vector<uint32_t> stamp;  ///< #V
  std::vector<int> local;       ///< #V local index while stamped
  std::vector<int> vertices;    ///< local index -> cage vertex
  uint32_t current = 0;
  void start(size_t cage_vertices) {
    if (stamp.size() != cage_vertices)
      stamp.assign(cage_vertices, 0), local.assign(cage_vertices, 0);
    if (++current == 0) std::fill(stamp.begin(), stamp.end(), 0), current = 1;
    vertices.clear();
  }
  /// The local index of cage vertex v, numbering it if new.
  int index(int v) {
    const size_t i = static_cast<size_t>(v);
    if (stamp[i] != current) {
      stamp[i] = current;
      local[i] = static_cast<int>(vertices.size());
      vertices.push_back(v);
    }
    return local[i];
  }
};

}  // namespace

void DeformerState::build_stencil_weights() {
  // Per group: each lane's limit position and derivative weights over cage vertices (basis of its
  // patch times the stencils of the patch's points, in double), accumulated on the support the
  // lanes share; then the support sorted by cage vertex and the weights stored relative to its
  // first vertex. Built in parallel, concatenated in group order.
  struct Built {
    std::vector<int32_t> support;
    std::vector<float> weights;
  };
  std::vector<Built> built(stencil_groups.size());
  size_t first_group = 0;
  while (first_group < groups.size() && groups[first_group].stencil < 0) ++first_group;
  const LimitSurfaceImpl& S = surface_impl(*surface);
  const size_t cage_vertices = static_cast<size_t>(S.cage_vertices);
  tbb::enumerable_thread_specific<SupportScratch> scratch;
  tbb::parallel_for(
      tbb::blocked_range<size_t>(0, stencil_groups.size(), 16),
      [&](const tbb::blocked_range<size_t>& r) {
        SupportScratch& sc = scratch.local();
        std::vector<double> acc;  // local index * 3 * kLanes + component * kLanes + lane
        std::vector<int> order;
        for (size_t sgi = r.begin(); sgi < r.end(); ++sgi) {
          const size_t slot0 = static_cast<size_t>(kernel::kLanes) * (first_group + sgi);
          sc.start(cage_vertices);
          acc.clear();
          for (int l = 0; l < kernel::kLanes; ++l) {
            const VertexSite site = this->site(slot0 + static_cast<size_t>(l));
            const PatchInfo& pi = patches[static_cast<size_t>(site.patch)];
            double wP[20], wDu[20], wDv[20];
            S.patches->EvaluateBasis(pi.handle, double(site.u), double(site.v), wP, wDu, wDv);
            const double corr =
                LimitSurfaceImpl::derivative_correction(S.patches->GetPatchParam(pi.handle));
            const int* cvs = &patch_cvs[static_cast<size_t>(pi.compact_offset)];
            for (int k = 0; k < pi.ncv; ++k) {
              const ControlStencils::Stencil cs = point_stencil(cvs[k]);
              const double w[3] = {wP[k], wDu[k] * corr, wDv[k] * corr};
              for (int e = 0; e < cs.size; ++e) {
                const size_t j = static_cast<size_t>(sc.index(cs.vertex[e]));
                if (acc.size() < (j + 1) * 3 * kernel::kLanes)
                  acc.resize((j + 1) * 3 * kernel::kLanes, 0.0);
                for (int c = 0; c < 3; ++c)
                  acc[(j * 3 + static_cast<size_t>(c)) * kernel::kLanes + static_cast<size_t>(l)] +=
                      w[c] * cs.weight[e];
              }
            }
          }
          // Sorted by cage vertex: a group reads the cage in order.
          order.resize(sc.vertices.size());
          for (size_t j = 0; j < order.size(); ++j) order[j] = static_cast<int>(j);
          std::sort(order.begin(), order.end(),
                    [&](int a, int b) { return sc.vertices[size_t(a)] < sc.vertices[size_t(b)]; });
          Built& b = built[sgi];
          b.support.resize(order.size());
          for (size_t j = 0; j < order.size(); ++j) b.support[j] = sc.vertices[size_t(order[j])];
          // support[0]'s weights are implied by the relative form (deform_kernel.h).
          b.weights.resize((order.size() - 1) * 3 * kernel::kLanes);
          for (size_t j = 1; j < order.size(); ++j)
            for (size_t k = 0; k < 3 * static_cast<size_t>(kernel::kLanes); ++k)
              b.weights[(j - 1) * 3 * kernel::kLanes + k] =
                  float(acc[static_cast<size_t>(order[j]) * 3 * kernel::kLanes + k]);
        }
      });
  size_t support_total = 0, weight_total = 0;
  for (const Built& b : built) support_total += b.support.size(), weight_total += b.weights.size();
  support_vertex.reserve(support_total);
  stencil_weights.reserve(weight_total);
  for (size_t sgi = 0; sgi < stencil_groups.size(); ++sgi) {
    kernel::StencilGroup& sg = stencil_groups[sgi];
    sg.support_begin = static_cast<int>(support_vertex.size());
    sg.size = static_cast<int>(built[sgi].support.size());
    sg.weights = stencil_weights.size();
    support_vertex.insert(support_vertex.end(), built[sgi].support.begin(),
                          built[sgi].support.end());
    stencil_weights.insert(stencil_weights.end(), built[sgi].weights.begin(),
                           built[sgi].weights.end());
  }
}

void DeformerState::build_rest_frames(const float* rest_cage, const float* rest_skin) {
  // Rest frames with the same kernels deform() uses, so the rest pose reproduces the input: the
  // vectorised frames where both are regular, the scalar rules (fallbacks included) elsewhere.
  CageState st;
  prepare(rest_cage, st);
  kernel::Pose pose{st.local_cvs.data(), st.origins.data(), st.corners.data(), rest_cage};
  // Each vertex's limit rule, from the rest pose (LimitRule); the kernel defers the lanes whose
  // rule is not kDirect.
  limit_rule.assign(slot_count(), kDirect);
  group_nondirect.assign(groups.size(), 0);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, groups.size(), 256),
                    [&](const tbb::blocked_range<size_t>& r) {
                      for (size_t g = r.begin(); g < r.end(); ++g)
                        for (int l = 0; l < kernel::kLanes; ++l) {
                          const size_t slot = kernel::kLanes * g + static_cast<size_t>(l);
                          limit_rule[slot] = choose_limit_rule(*this, site(slot), st);
                          if (limit_rule[slot] != kDirect)
                            group_nondirect[g] = static_cast<uint8_t>(group_nondirect[g] | 1u << l);
                        }
                    });
  const kernel::Layout L = layout();
  constexpr size_t kChunk = 64;
  tbb::parallel_for(
      tbb::blocked_range<size_t>(0, groups.size(), kChunk),
      [&](const tbb::blocked_range<size_t>& r) {
        std::vector<kernel::GroupFrames> frames(kChunk);
        for (size_t g0 = r.begin(); g0 < r.end(); g0 += kChunk) {
          const size_t g1 = std::min(r.end(), g0 + kChunk);
          kern->frames(L, pose, g0, g1, frames.data());
          for (size_t g = g0; g < g1; ++g) {
            const kernel::GroupFrames& f = frames[g - g0];
            // Mixed groups clear limit_ok on Gregory lanes themselves.
            const bool regular = groups[g].patch < 0 ||
                                 kernel_patches[static_cast<size_t>(groups[g].patch)].regular >= 0;
            for (int l = 0; l < kernel::kLanes; ++l) {
              const size_t slot = kernel::kLanes * g + static_cast<size_t>(l);
              VertexFrames vf;
              if (regular && limit_rule[slot] == kDirect && (f.limit_ok >> l & 1u) &&
                  (f.cage_ok >> l & 1u)) {
                for (int k = 0; k < 9; ++k) {
                  vf.Rl[k / 3][k % 3] = f.Rl[k][l];
                  vf.Rc[k / 3][k % 3] = f.Rc[k][l];
                }
                for (int c = 0; c < 3; ++c) {
                  vf.xl[c] = f.xl[c][l];
                  vf.xc[c] = f.xc[c][l];
                }
              } else {
                vertex_frames(*this, site(slot), st, limit_rule[slot], vf);
              }
              RestFrames rf;
              quat_from_matrix(vf.Rl, rf.ql);
              quat_from_matrix(vf.Rc, rf.qc);
              std::memcpy(rf.xl, vf.xl, sizeof rf.xl);
              std::memcpy(rf.xc, vf.xc, sizeof rf.xc);
              set_rest_frames(slot, rf);
              // The bind-time skin's offsets in the four pure rest frames (deform_kernel.h).
              const float* skin = rest_skin + 3 * static_cast<size_t>(slot_vertex[slot]);
              const float* rotations[2] = {rf.ql, rf.qc};
              const float* origins[2] = {rf.xl, rf.xc};
              for (int r = 0; r < 2; ++r)
                for (int o = 0; o < 2; ++o) {
                  float d[3], off[3];
                  for (int c = 0; c < 3; ++c) d[c] = skin[c] - origins[o][c];
                  detail::rotate_by_inverse(rotations[r], d, off);
                  for (int c = 0; c < 3; ++c)
                    bind_offsets[static_cast<size_t>(kernel::kOffLL + 3 * (2 * r + o) + c) *
                                     slot_count() +
                                 slot] = off[c];
                }
            }
          }
        }
      });
}

namespace {

/// Which patches' vertices go into stencil groups (deform_kernel.h): those where evaluating each
/// vertex from weights over the cage (support size S per vertex) costs less than computing the
/// patch's control points every pose (the sum C of their stencil sizes). A patch with m vertices
/// goes there when m * S < C: deep patches around extraordinary vertices and along semi-sharp
/// creases hold a few vertices each but need 16 points of ~10 weights (~130 near a valence-64
/// pole); a regular patch of the cage (C = 16 = S) never does. Gregory patches always do (the
/// patch path evaluates them one vertex at a time).
std::vector<char> choose_stencil_patches(const DeformerState& m,
                                         const std::vector<int>& patch_vertices) {
  std::vector<char> out(m.patches.size(), 0);
  const size_t cage_vertices = static_cast<size_t>(surface_impl(*m.surface).cage_vertices);
  tbb::enumerable_thread_specific<SupportScratch> scratch;
  tbb::parallel_for(tbb::blocked_range<size_t>(0, m.patches.size(), 64),
                    [&](const tbb::blocked_range<size_t>& r) {
                      SupportScratch& sc = scratch.local();
                      for (size_t p = r.begin(); p < r.end(); ++p) {
                        const PatchInfo& pi = m.patches[p];
                        if (!pi.regular) {
                          out[p] = 1;
                          continue;
                        }
                        const int* cvs = &m.patch_cvs[static_cast<size_t>(pi.compact_offset)];
                        size_t cost = 0;
                        sc.start(cage_vertices);
                        for (int k = 0; k < pi.ncv; ++k) {
                          const ControlStencils::Stencil cs = m.point_stencil(cvs[k]);
                          cost += static_cast<size_t>(cs.size);
                          for (int e = 0; e < cs.size; ++e) sc.index(cs.vertex[e]);
                        }
                        const size_t size = sc.vertices.size();
                        out[p] = static_cast<size_t>(patch_vertices[p]) * size < cost;
                      }
                    });
  return out;
}

}  // namespace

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
  m.surface = std::move(surface);
  const Far::PatchTable& pt = *surface_impl(*m.surface).patches;

  const size_t n = t.skin_vertex_count();
  std::vector<int> vertex_patch(n, -1);
  // Patches are looked up once; PatchInfo is shared by every vertex on the same patch.
  std::vector<int> patch_slot(static_cast<size_t>(pt.GetNumPatchesTotal()), -1);
  std::vector<int> cv_slot(static_cast<size_t>(m.surface->control_point_count()), -1);
  // The patch lookups (a quadtree descent each) in parallel, the slot numbering in skin order.
  std::vector<const Far::PatchTable::PatchHandle*> handle(n, nullptr);
  tbb::parallel_for(tbb::blocked_range<size_t>(0, n, 4096),
                    [&](const tbb::blocked_range<size_t>& r) {
                      for (size_t i = r.begin(); i < r.end(); ++i) {
                        const BoundLocation& l = t.locations()[i];
                        if (l.ptex_face >= 0)
                          handle[i] = &surface_impl(*m.surface).find_patch(l.ptex_face, l.u, l.v);
                      }
                    });
  std::vector<int> patch_vertices;  // bound vertices per PatchInfo
  for (size_t i = 0; i < n; ++i) {
    const BoundLocation& l = t.locations()[i];
    if (l.ptex_face < 0) continue;
    const Far::PatchTable::PatchHandle& h = *handle[i];
    int& slot = patch_slot[h.patchIndex];
    if (slot < 0) {
      PatchInfo pi;
      pi.handle = h;
      pi.cv_offset = h.vertIndex;
      const Far::PatchParam& param = pt.GetPatchParam(h);
      pi.regular =
          pt.GetPatchArrayDescriptor(h.arrayIndex).GetType() == Far::PatchDescriptor::REGULAR;
      pi.boundary = static_cast<uint8_t>(param.GetBoundary());
      pi.scale = 1.0f / param.GetParamFraction();
      pi.u0 = float(param.GetU());
      pi.v0 = float(param.GetV());
      pi.ptex = l.ptex_face;
      pi.ncv = pt.GetPatchArrayDescriptor(h.arrayIndex).GetNumControlVertices();
      slot = static_cast<int>(m.patches.size());
      m.patches.push_back(pi);
      patch_vertices.push_back(0);
    }
    ++patch_vertices[static_cast<size_t>(slot)];
    vertex_patch[i] = slot;
  }
  // The patches' points, numbered compactly (shared between patches), and their stencils.
  std::vector<int>& points = m.points;
  for (PatchInfo& pi : m.patches) {
    pi.compact_offset = static_cast<int>(m.patch_cvs.size());
    const Far::ConstIndexArray cvs = pt.GetPatchVertices(pi.handle);
    for (int k = 0; k < pi.ncv; ++k) {
      int& compact = cv_slot[cvs[k]];
      if (compact < 0) {
        compact = static_cast<int>(points.size());
        points.push_back(cvs[k]);
      }
      m.patch_cvs.push_back(compact);
    }
  }
  // A skin that reads a quarter of the surface's points or more (dense skins on cages with many
  // extraordinary vertices) shares the surface's full table, factorized once per affector;
  // sparser ones factorize their own points.
  const LimitSurfaceImpl& S = surface_impl(*m.surface);
  if (4 * points.size() >=
      static_cast<size_t>(S.refined_vertices) + static_cast<size_t>(S.local_points))
    m.shared_stencils = &S.all_stencils();
  else
    m.own_stencils = S.factorize(points);
  const std::vector<char> in_stencils = choose_stencil_patches(m, patch_vertices);
  // Points computed every pose: those of the patches evaluated from them.
  std::vector<char> per_pose(points.size(), 0);
  for (size_t p = 0; p < m.patches.size(); ++p) {
    PatchInfo& pi = m.patches[p];
    pi.pose_points = !in_stencils[p];
    if (pi.pose_points)
      for (int k = 0; k < pi.ncv; ++k)
        per_pose[static_cast<size_t>(
            m.patch_cvs[static_cast<size_t>(pi.compact_offset) + static_cast<size_t>(k)])] = 1;
    m.regular_slot.push_back(pi.pose_points && pi.regular ? m.regular_count++ : -1);
    m.kernel_patches.push_back(
        {pi.u0, pi.v0, pi.scale, pi.boundary, m.regular_slot.back(), pi.ptex});
  }
  m.build_slots(t, vertex_patch, in_stencils);
  m.build_stencil_weights();

  m.stencil_begin.push_back(0);
  for (size_t i = 0; i < points.size(); ++i) {
    if (!per_pose[i]) continue;
    m.pose_cvs.push_back(static_cast<int>(i));
    const ControlStencils::Stencil s = m.point_stencil(static_cast<int>(i));
    m.stencil_vertex.insert(m.stencil_vertex.end(), s.vertex, s.vertex + s.size);
    m.stencil_weight.insert(m.stencil_weight.end(), s.weight, s.weight + s.size);
    m.stencil_begin.push_back(static_cast<int>(m.stencil_vertex.size()));
  }
  m.build_rest_frames(t.rest_cage().positions.data(), t.rest_skin().data());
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
  s.patches = m.patches.size();
  s.pose_points = m.pose_cvs.size();
  s.pose_weights = m.stencil_vertex.size();
  auto bytes = [](const auto& v) { return v.size() * sizeof(v[0]); };
  s.runtime_bytes =
      bytes(m.patches) + bytes(m.regular_slot) + bytes(m.pose_cvs) + bytes(m.patch_cvs) +
      (m.own_stencils.blocks.empty()
           ? 0
           : bytes(m.own_stencils.blocks[0].vertex) + bytes(m.own_stencils.blocks[0].weight)) +
      bytes(m.own_stencils.size) * 3 + bytes(m.points) + bytes(m.stencil_begin) +
      bytes(m.stencil_vertex) + bytes(m.stencil_weight) + bytes(m.stencil_groups) +
      bytes(m.support_vertex) + bytes(m.stencil_weights) + bytes(m.kernel_patches) +
      bytes(m.groups) + bytes(m.slot_vertex) + bytes(m.slot_patch) + bytes(m.slot_u) +
      bytes(m.slot_v) + bytes(m.rest) + bytes(m.bind_offsets) + bytes(m.unbound) +
      bytes(m.limit_rule) + bytes(m.group_nondirect);
  return s;
}

namespace {

/// conj(a) b for unit quaternions (w, x, y, z): the rotation from frame a to frame b, which a rigid
/// motion of both leaves unchanged (up to sign).
inline void relative_quat(const float a[4], const float b[4], float out[4]) {
  out[0] = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
  const float av[3] = {a[1], a[2], a[3]}, bv[3] = {b[1], b[2], b[3]};
  float c[3];
  detail::cross3(av, bv, c);
  for (int k = 0; k < 3; ++k) out[1 + k] = a[0] * bv[k] - b[0] * av[k] - c[k];
}

/// nlerp(ql, qc, r) along the arc the rest frames were blended along (quat_nlerp's shorter arc at
/// rest): qc's sign is chosen so that the relative rotation conj(ql) qc matches the rest one. A
/// shorter-arc test on the pose itself flips under rounding when the two frames are ~180° apart,
/// which a rigid motion of the cage must not do; the comparison of relative rotations is well
/// conditioned (their dot product is near +-1).
inline void blend_along_rest_arc(const float ql[4], const float qc[4], const float ql_rest[4],
                                 const float qc_rest[4], float r, float out[4]) {
  float rel_rest[4], rel_now[4];
  relative_quat(ql_rest, qc_rest, rel_rest);
  if (rel_rest[0] < 0.0f)  // the rest blend's shorter arc (quat_nlerp)
    for (float& x : rel_rest) x = -x;
  relative_quat(ql, qc, rel_now);
  const float d = rel_now[0] * rel_rest[0] + rel_now[1] * rel_rest[1] + rel_now[2] * rel_rest[2] +
                  rel_now[3] * rel_rest[3];
  const float sc = d < 0.0f ? -r : r;
  float q[4], n2 = 0.0f;
  for (int i = 0; i < 4; ++i) {
    q[i] = (1.0f - r) * ql[i] + sc * qc[i];
    n2 += q[i] * q[i];
  }
  if (!(n2 > 1e-20f)) {  // antipodal frames blended half way: keep the limit frame
    std::memcpy(out, ql, 4 * sizeof(float));
    return;
  }
  const float inv = 1.0f / std::sqrt(n2);
  for (int i = 0; i < 4; ++i) out[i] = q[i] * inv;
}

/// The scalar deform of one slot (everything the vectorised kernel defers).
void deform_slot(const DeformerState& m, const CageState& st, const kernel::Inputs& in,
                 size_t slot) {
  const size_t i = static_cast<size_t>(m.slot_vertex[slot]);
  const float vin[3] = {in.skin[3 * i], in.skin[3 * i + 1], in.skin[3 * i + 2]};
  const float blend = in.influence ? in.strength * in.influence[i] : in.strength;
  float* dst = in.out + 3 * i;
  if (blend == 0.0f) {
    for (int c = 0; c < 3; ++c) dst[c] = vin[c];
    return;
  }
  const float tt = in.translation ? in.translation[i] : in.uniform_translation;
  const float rr = in.rotation ? in.rotation[i] : in.uniform_rotation;
  VertexFrames f;
  vertex_frames_for(m, m.site(slot), st, m.limit_rule[slot], tt, rr, f);
  const RestFrames rf = m.rest_frames(slot);

  // R_rest^T is applied as the inverse rotation of the rest quaternion (cheaper than a matrix).
  float R_now[3][3];
  const float* q_rest = rr == 0.0f ? rf.ql : rf.qc;
  float q_mixed[4];
  if (rr != 0.0f && rr != 1.0f) {
    float ql[4], qc[4], q[4];
    quat_from_matrix(f.Rl, ql);
    quat_from_matrix(f.Rc, qc);
    blend_along_rest_arc(ql, qc, rf.ql, rf.qc, rr, q);
    matrix_from_quat(q, R_now);
    quat_nlerp(rf.ql, rf.qc, rr, q_mixed);
    q_rest = q_mixed;
  } else {
    std::memcpy(R_now, rr == 0.0f ? f.Rl : f.Rc, sizeof R_now);
  }
  float x_now[3], x_rest[3], d[3], off[3];
  if (tt == 0.0f || tt == 1.0f) {  // the memo's pure types: exact, and no lerp
    std::memcpy(x_now, tt == 0.0f ? f.xl : f.xc, sizeof x_now);
    std::memcpy(x_rest, tt == 0.0f ? rf.xl : rf.xc, sizeof x_rest);
  } else {
    for (int c = 0; c < 3; ++c) {
      x_now[c] = f.xl[c] + tt * (f.xc[c] - f.xl[c]);
      x_rest[c] = rf.xl[c] + tt * (rf.xc[c] - rf.xl[c]);
    }
  }
  for (int c = 0; c < 3; ++c) d[c] = in.offset_src[3 * i + c] - x_rest[c];
  detail::rotate_by_inverse(q_rest, d, off);
  for (int c = 0; c < 3; ++c) {
    const float v = R_now[c][0] * off[0] + R_now[c][1] * off[1] + R_now[c][2] * off[2] + x_now[c];
    dst[c] = blend == 1.0f ? v : vin[c] + blend * (v - vin[c]);
  }
}

}  // namespace

void Deformer::deform(const DeformInputs& in, Span<float> out) const {
  const Impl& m = *impl_;
  const BindTable& t = *table_;
  const size_t n = t.skin_vertex_count();
  const CageTopology& topo = t.rest_cage().topology;

  // Everything is validated before the first write.
  if (in.cage_positions.size != 3 * static_cast<size_t>(topo.vertex_count))
    throw Error(ErrorCode::TopologyMismatch, "affector vertices changed from " +
                                                 std::to_string(topo.vertex_count) + " to " +
                                                 std::to_string(in.cage_positions.size / 3));
  validate_points(in.cage_positions.data, in.cage_positions.size, "affector");
  const float* skin = in.skin_positions.empty() ? t.rest_skin().data() : in.skin_positions.data;
  if (!in.skin_positions.empty()) {
    if (in.skin_positions.size != 3 * n)
      throw Error(ErrorCode::SizeMismatch, "skin vertices changed from " + std::to_string(n) +
                                               " to " + std::to_string(in.skin_positions.size / 3));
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
    throw Error(ErrorCode::SizeMismatch, "output has room for " + std::to_string(out.size / 3) +
                                             " vertices, the skin has " + std::to_string(n));
  check_unit_weights(in.translation_weights, n, "translation weight");
  check_unit_weights(in.rotation_weights, n, "rotation weight");
  check_unit_weights(in.influence, n, "influence");
  for (const auto& [w, what] : {std::pair{in.uniform_translation_weight, "translation weight"},
                                std::pair{in.uniform_rotation_weight, "rotation weight"}})
    if (w && !(*w >= 0.0f && *w <= 1.0f))
      throw Error(ErrorCode::OutOfRange, std::string("uniform ") + what + " is outside [0, 1]");
  if (!(in.strength >= 0.0f && in.strength <= 1.0f))
    throw Error(ErrorCode::OutOfRange, "strength is outside [0, 1]");

  if (in.strength == 0.0f) {  // the identity (a rigger animating the modifier off): no work
    if (out.data != skin) std::memmove(out.data, skin, 3 * n * sizeof(float));
    return;
  }

  kernel::Inputs k;
  k.skin = skin;
  k.offset_src = in.offsets == OffsetSource::Bind ? t.rest_skin().data() : skin;
  k.offsets_from_bind = k.offset_src == t.rest_skin().data();
  k.translation = !in.translation_weights.empty() ? in.translation_weights.data
                  : in.uniform_translation_weight ? nullptr
                                                  : t.translation_weights().data();
  k.rotation = !in.rotation_weights.empty() ? in.rotation_weights.data
               : in.uniform_rotation_weight ? nullptr
                                            : t.rotation_weights().data();
  k.uniform_translation = in.uniform_translation_weight.value_or(0.0f);
  k.uniform_rotation = in.uniform_rotation_weight.value_or(0.0f);
  k.influence = in.influence.empty() ? nullptr : in.influence.data;
  k.strength = in.strength;
  k.out = out.data;

  // Per-frame state proportional to the cage, not the skin, in reused buffers.
  struct Lent {
    const DeformerState& m;
    std::unique_ptr<CageState> st;
    ~Lent() { m.return_state(std::move(st)); }
  } lent{m, m.borrow_state()};
  CageState& st = *lent.st;
  m.prepare(in.cage_positions.data, st);
  const kernel::Pose pose{st.local_cvs.data(), st.origins.data(), st.corners.data(),
                          in.cage_positions.data};
  const kernel::Layout L = m.layout();

  constexpr size_t kChunk = 64;  // groups per kernel call: the deferred slots fit on the stack
  tbb::parallel_for(tbb::blocked_range<size_t>(0, m.groups.size(), kChunk),
                    [&](const tbb::blocked_range<size_t>& r) {
                      int32_t deferred[kChunk * kernel::kLanes];
                      for (size_t g0 = r.begin(); g0 < r.end(); g0 += kChunk) {
                        const size_t g1 = std::min(r.end(), g0 + kChunk);
                        const size_t nd = m.kern->deform(L, pose, k, g0, g1, deferred);
                        for (size_t j = 0; j < nd; ++j)
                          deform_slot(m, st, k, static_cast<size_t>(deferred[j]));
                      }
                    });
  if (out.data != skin)
    for (const int32_t i : m.unbound)
      std::memcpy(out.data + 3 * static_cast<size_t>(i), skin + 3 * static_cast<size_t>(i),
                  3 * sizeof(float));
}

}  // namespace ptf
