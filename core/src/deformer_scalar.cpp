// The deformer's per-vertex path (deformer_state.h): a vertex's limit and cage frames with every
// fallback rule, the blend of fractional rotation weights along the rest pose's arc, and the
// deform of the slots the vectorised kernel defers. The kernel (deform_kernel.inc) computes the
// common case with the same rules (scalar_rules.h).
#include <cmath>
#include <cstring>

#include "deformer_state.h"
#include "ptframes/frame.h"
#include "ptframes/limit_surface.h"
#include "vec.h"

namespace ptf {

using detail::matrix_from_quat;
using detail::quat_from_matrix;
using detail::quat_nlerp;
using rules::kMinSin2;
using rules::kRestMaxConditioning;
using rules::kRestMinSin2;

namespace {

/// The cage's bilinear point and derivatives on a ptex sub-quad given as 12 floats.
inline void eval_cage(const float* q, float u, float v, float C[3], float Cu[3], float Cv[3]) {
  rules::bilinear_from_offsets(q, q + 3, q + 6, q + 9, u, v, C, Cu, Cv);
}

/// eval_cage's point alone (same arithmetic, so the same result).
inline void cage_point(const float* q, float u, float v, float C[3]) {
  rules::bilinear_from_offsets(q, q + 3, q + 6, q + 9, u, v, C);
}

/// Sub-quad Newell normal fallback for a cage frame whose bilinear derivatives degenerate.
inline bool cage_rotation_fallback(const float* q, float R[3][3]) {
  // The Newell normal and the edges are translation-invariant: corner 0 at the origin.
  double corners[4][3] = {}, fallback[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  for (int k = 1; k < 4; ++k)
    for (int c = 0; c < 3; ++c) corners[k][c] = q[3 * k + c];
  SurfaceSample s{};
  Frame f;
  const bool ok = cage_frame(s, corners, fallback, f);  // f.R = identity when !ok
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R[r][c] = float(f.R[r][c]);
  return ok;
}

/// Where rule `rule` (kNearer4 .. kCageRotation - 1) evaluates the limit frame of `site`.
inline VertexSite rule_site(const DeformerState& m, const VertexSite& site, int rule) {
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
  return near;
}

/// The limit rotation of `site` by rule `rule` (kDirect .. kCageRotation - 1); false where it
/// defines no plane at the given threshold. Du, Dv: the site's own derivatives (kDirect).
inline bool limit_rotation_by(const DeformerState& m, const VertexSite& site, const CageState& st,
                              const float Du[3], const float Dv[3], int rule, float min_sin2,
                              float R[3][3]) {
  if (rule == kDirect) return rules::rotation_from_derivatives(Du, Dv, R, min_sin2);
  float P2[3], Du2[3], Dv2[3];
  m.eval_limit(rule_site(m, site, rule), st, P2, Du2, Dv2, /*exact=*/true);
  return rules::rotation_from_derivatives(Du2, Dv2, R, min_sin2);
}

/// The derivatives from weights wDu, wDv (#count, up to a common factor) over points x (#count by
/// 3, relative to point 0) into du, dv, and the sizes gu = sum |wDu_k| |x_k| and gv (likewise)
/// they have before their terms cancel.
///   lengths  |x_k| for each k, or null (computed here)
inline void derivative_sums(const double* wDu, const double* wDv, const double* x, int count,
                            const double* lengths, double du[3], double dv[3], double& gu,
                            double& gv) {
  du[0] = du[1] = du[2] = dv[0] = dv[1] = dv[2] = gu = gv = 0;
  for (int k = 1; k < count; ++k) {
    const double* d = x + 3 * static_cast<size_t>(k);
    const double len = lengths ? lengths[k] : std::sqrt(detail::dot3(d, d));
    for (int c = 0; c < 3; ++c) du[c] += wDu[k] * d[c], dv[c] += wDv[k] * d[c];
    gu += std::abs(wDu[k]) * len;
    gv += std::abs(wDv[k]) * len;
  }
}

/// Whether a frame from derivatives du, dv of sizes gu, gv before cancelling (derivative_sums) is
/// well conditioned: rounding the points by a relative epsilon turns it by at most about
/// kRestMaxConditioning epsilon. That bound is (gu / |du| + gv / |dv|) / sin(du, dv). Relative
/// sizes and an angle only: a rotation, a translation or a scaling of the cage leaves the verdict
/// unchanged, where absolute thresholds on |Du| would pass a derivative that is nothing but
/// rounding (a fold of faces back to back).
inline bool well_conditioned(const double du[3], const double dv[3], double gu, double gv) {
  double N[3];
  detail::cross3(du, dv, N);
  const double lu = std::sqrt(detail::dot3(du, du)), lv = std::sqrt(detail::dot3(dv, dv));
  const double ln = std::sqrt(detail::dot3(N, N));
  return lu > 0 && lv > 0 && (gu / lu + gv / lv) * lu * lv <= double(kRestMaxConditioning) * ln;
}

/// The rest verdicts on the limit frame of `site` by rule `rule`: whether it defines a plane with
/// the rest margin (kRestMinSin2) and whether it is well conditioned, on a regular patch from its
/// B-spline bases in double over the pose's local points (relative to point 0), else from the
/// exact basis (evaluated once for both). A pose computes a regular patch's derivatives as a float
/// tensor product, which differs from these by a rounding: far inside the hundredfold margin of
/// kRestMinSin2 over the pose's kMinSin2.
inline void rest_rule_verdict(const DeformerState& m, const VertexSite& site, int rule,
                              const CageState& rest, bool& plane, bool& conditioned) {
  const VertexSite at = rule == kDirect ? site : rule_site(m, site, rule);
  const int slot = m.regular_slot[at.patch];
  double wDu[kMaxExactPoints], wDv[kMaxExactPoints], x[kMaxExactPoints * 3];
  int count = 16;
  const double* lengths = nullptr;
  double scale = 1;  // ptex parameter per patch parameter of wDu, wDv
  if (slot >= 0) {
    if (!rest.local_lengths.empty()) lengths = &rest.local_lengths[16 * static_cast<size_t>(slot)];
    const PatchInfo& pi = m.patches[at.patch];
    float s, t;
    pi.patch_coords(at.u, at.v, s, t);
    double bs[4], ds[4], bt[4], dt[4];
    rules::bspline_basis(double(s), pi.boundary & 8, pi.boundary & 2, bs, ds);
    rules::bspline_basis(double(t), pi.boundary & 1, pi.boundary & 4, bt, dt);
    const float* local = &rest.local_cvs[64 * static_cast<size_t>(slot)];
    for (int k = 0; k < 16; ++k) {
      wDu[k] = ds[k % 4] * bt[k / 4];
      wDv[k] = bs[k % 4] * dt[k / 4];
      for (int c = 0; c < 3; ++c) x[3 * k + c] = local[4 * k + c];
    }
    scale = double(pi.scale);
  } else {
    DeformerState::ExactBasis b;
    m.exact_basis(at, rest, b);
    count = b.count;
    for (int k = 0; k < count; ++k) {
      wDu[k] = b.wDu[k], wDv[k] = b.wDv[k];
      for (int c = 0; c < 3; ++c) x[3 * k + c] = b.x[3 * k + c] - b.x[c];
    }
  }
  double du[3], dv[3], gu, gv;
  derivative_sums(wDu, wDv, x, count, lengths, du, dv, gu, gv);
  double Du[3], Dv[3], N[3];
  for (int c = 0; c < 3; ++c) Du[c] = scale * du[c], Dv[c] = scale * dv[c];
  detail::cross3(Du, Dv, N);
  plane = rules::derivatives_define_plane(detail::dot3(Du, Du), detail::dot3(Dv, Dv),
                                          detail::dot3(N, N), double(kRestMinSin2));
  conditioned = plane && well_conditioned(du, dv, gu, gv);
}

}  // namespace

void DeformerState::exact_basis(const VertexSite& site, const CageState& st, ExactBasis& b) const {
  const PatchInfo& pi = patches[site.patch];
  const LimitSurfaceImpl& impl = surface_impl(*surface);
  b.count = impl.basis(pi.handle, double(site.u), double(site.v), b.wP, b.wDu, b.wDv);
  const int* cvs = &patch_cvs[static_cast<size_t>(pi.compact_offset)];
  for (int k = 0; k < b.count; ++k) {
    double* x = b.x + 3 * static_cast<size_t>(k);
    if (pi.pose_points || st.all_points) {
      for (int c = 0; c < 3; ++c) x[c] = st.cp[4 * static_cast<size_t>(cvs[k]) + c];
      continue;
    }
    // A patch of the stencil groups has no points in the pose state: this path only runs for its
    // vertices when the kernel defers them (degenerate frames, fractional rotation weights), so
    // its points are computed here from the surface's stencils.
    const ControlStencils::Stencil cs = point_stencil(cvs[k]);
    x[0] = x[1] = x[2] = 0;
    for (int e = 0; e < cs.size; ++e)
      for (int c = 0; c < 3; ++c) x[c] += cs.weight[e] * double(st.cage[3 * cs.vertex[e] + c]);
  }
}

uint8_t choose_limit_rule(const DeformerState& m, const VertexSite& site, const CageState& rest) {
  // The first rule whose frame is well conditioned; where none is (every point of the patch sits
  // on a degenerate piece of surface, as on a face with two distinct vertices, whose derivatives
  // cancel exactly because its points repeat exactly), the first that defines a plane.
  int first_plane = kCageRotation;
  for (int rule = kDirect; rule < kCageRotation; ++rule) {
    bool plane = false, conditioned = false;
    rest_rule_verdict(m, site, rule, rest, plane, conditioned);
    if (conditioned) return static_cast<uint8_t>(rule);
    if (plane && first_plane == kCageRotation) first_plane = rule;
  }
  return static_cast<uint8_t>(first_plane);
}

bool choose_cage_newell(const DeformerState& m, const VertexSite& site, const CageState& rest) {
  float C[3], Cu[3], Cv[3], R[3][3];
  eval_cage(rest.corners.data() + 12 * static_cast<size_t>(site.quad), site.u, site.v, C, Cu, Cv);
  return !rules::rotation_from_derivatives(Cu, Cv, R, kRestMinSin2);
}

void vertex_frames(const DeformerState& m, const VertexSite& site, const CageState& st, int rule,
                   bool newell, VertexFrames& f) {
  float buf[12];
  const float* q = st.quad(*m.surface, site, buf);
  float Du[3], Dv[3], Cu[3], Cv[3];
  m.eval_limit(site, st, f.xl, Du, Dv);
  eval_cage(q, site.u, site.v, f.xc, Cu, Cv);
  const bool cage_ok = (!newell && rules::rotation_from_derivatives(Cu, Cv, f.Rc)) ||
                       cage_rotation_fallback(q, f.Rc);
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
namespace {

/// The frames a vertex with weights (t, r) needs, skipping what the weights do not use: LIMIT and
/// POLY_TRANSLATION (r = 0) need no cage rotation, POLY (r = t = 1) no limit evaluation. Whenever
/// a skipped part could matter (a degenerate rotation that falls back to the other frame) this
/// defers to vertex_frames, so the result is always the one vertex_frames gives.
inline void vertex_frames_for(const DeformerState& m, const VertexSite& site, const CageState& st,
                              int rule, bool newell, float t, float r, VertexFrames& f) {
  float buf[12];
  const float* q = st.quad(*m.surface, site, buf);
  if (r == 0.0f && rule == kDirect) {
    float Du[3], Dv[3];
    m.eval_limit(site, st, f.xl, Du, Dv);
    if (rules::rotation_from_derivatives(Du, Dv, f.Rl)) {
      if (t > 0.0f) {
        cage_point(q, site.u, site.v, f.xc);
      } else {
        std::memcpy(f.xc, f.xl, sizeof f.xc);
      }
      return;
    }
  } else if (r == 1.0f && t == 1.0f && !newell) {
    float Cu[3], Cv[3];
    eval_cage(q, site.u, site.v, f.xc, Cu, Cv);
    if (rules::rotation_from_derivatives(Cu, Cv, f.Rc)) {
      std::memcpy(f.xl, f.xc, sizeof f.xl);
      return;
    }
  }
  vertex_frames(m, site, st, rule, newell, f);
}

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

}  // namespace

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
  vertex_frames_for(m, m.site(slot), st, m.limit_rule[slot], m.cage_by_newell(slot), tt, rr, f);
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

}  // namespace ptf
