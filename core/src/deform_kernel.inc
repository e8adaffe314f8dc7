// The vectorised deform kernel, included by deform_kernel_<isa>.cpp with PTF_KERNEL_NS set
// (deform_kernel.h has the contract). Each including file is compiled for its own ISA, so nothing
// here may have external linkage except the namespace's `kernel`: an inline function shared by two
// ISAs' objects could be resolved by the linker to the wrong one. Hence no std:: algorithms and no
// shared headers with inline code, only builtins and the intrinsics' static inline functions.
//
// Lanes are eight floats (GCC/Clang vector extensions); the compiler lowers them to one AVX
// register or two SSE ones. The arithmetic per lane mirrors the per-vertex path in
// deformer_scalar.cpp.
#include <cstring>

#include "deform_kernel.h"
#include "degenerate_thresholds.h"

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#endif

namespace ptf::kernel::PTF_KERNEL_NS {
namespace {

/// Every helper is inlined into the two entry points (the compiler otherwise keeps the limit
/// evaluation out of line and spills its registers).
#define PTF_INLINE inline __attribute__((always_inline))

typedef float vf __attribute__((vector_size(32)));
typedef int32_t vi __attribute__((vector_size(32)));

PTF_INLINE vf load(const float* p) {
  vf v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
PTF_INLINE void store(float* p, vf v) {
  std::memcpy(p, &v, sizeof v);
}
PTF_INLINE vf splat(float x) {
  return vf{} + x;
}
PTF_INLINE vf select(vi mask, vf a, vf b) {
  return reinterpret_cast<vf>((reinterpret_cast<vi>(a) & mask) | (reinterpret_cast<vi>(b) & ~mask));
}
PTF_INLINE vf vmin(vf a, vf b) {
  return select(a < b, a, b);
}
PTF_INLINE vf vmax(vf a, vf b) {
  return select(a > b, a, b);
}
/// Lane bit l set where lane l of `mask` is set. Every mask here is a comparison's result or a
/// combination of them (each lane all ones or zero), so its sign bits are its lanes: one movemask
/// (a loop over the lanes extracted each one, a fifth of the kernel's time on a regular cage).
PTF_INLINE uint32_t bits(vi mask) {
#if defined(__AVX__)
  return static_cast<uint32_t>(_mm256_movemask_ps(reinterpret_cast<__m256>(mask)));
#elif defined(__SSE__)
  __m128 lo, hi;
  std::memcpy(&lo, &mask, 16);
  std::memcpy(&hi, reinterpret_cast<const char*>(&mask) + 16, 16);
  return static_cast<uint32_t>(_mm_movemask_ps(lo) | _mm_movemask_ps(hi) << 4);
#else
  uint32_t m = 0;
  for (int l = 0; l < kLanes; ++l) m |= (mask[l] ? 1u : 0u) << l;
  return m;
#endif
}

/// IEEE square root per lane (exactly rounded, like std::sqrt).
PTF_INLINE vf vsqrt(vf x) {
#if defined(__AVX__)
  return reinterpret_cast<vf>(_mm256_sqrt_ps(reinterpret_cast<__m256>(x)));
#elif defined(__SSE__)
  __m128 lo, hi;
  std::memcpy(&lo, &x, 16);
  std::memcpy(&hi, reinterpret_cast<const char*>(&x) + 16, 16);
  lo = _mm_sqrt_ps(lo);
  hi = _mm_sqrt_ps(hi);
  vf r;
  std::memcpy(&r, &lo, 16);
  std::memcpy(reinterpret_cast<char*>(&r) + 16, &hi, 16);
  return r;
#else
  vf r;
  for (int l = 0; l < kLanes; ++l) r[l] = __builtin_sqrtf(x[l]);
  return r;
#endif
}

struct V3 {
  vf x, y, z;
};
PTF_INLINE V3 cross(const V3& a, const V3& b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
PTF_INLINE vf dot(const V3& a, const V3& b) {
  return a.x * b.x + a.y * b.y + a.z * b.z;
}
PTF_INLINE V3 scale(const V3& a, vf s) {
  return {a.x * s, a.y * s, a.z * s};
}
PTF_INLINE V3 select3(vi m, const V3& a, const V3& b) {
  return {select(m, a.x, b.x), select(m, a.y, b.y), select(m, a.z, b.z)};
}

/// A rotation as its three columns: tangent, bitangent, normal.
struct Rot {
  V3 t, b, n;
};

/// Frame from first derivatives, lane by lane (rules::rotation_from_derivatives in
/// scalar_rules.h); returns the lanes whose derivatives define a plane.
PTF_INLINE vi rotation_from_derivatives(const V3& Du, const V3& Dv, Rot& R) {
  const V3 N = cross(Du, Dv);
  const vf lu2 = dot(Du, Du), lv2 = dot(Dv, Dv), ln2 = dot(N, N);
  const vi ok =
      (lu2 > rules::kMinLength2) & (lv2 > rules::kMinLength2) & (ln2 > rules::kMinSin2 * lu2 * lv2);
  // Degenerate lanes get harmless values (they are recomputed by the scalar path).
  const vf inv_n = 1.0f / vsqrt(select(ok, ln2, splat(1.0f)));
  const vf inv_t = 1.0f / vsqrt(select(ok, lu2, splat(1.0f)));
  R.n = scale(N, inv_n);
  R.t = scale(Du, inv_t);
  R.b = cross(R.n, R.t);
  return ok;
}

/// Uniform cubic B-spline basis and derivative at s with boundary phantom points folded in.
PTF_INLINE void bspline_basis(vf s, bool lo, bool hi, vf B[4], vf D[4]) {
  static constexpr float k0[4] = {1.0f / 6, 4.0f / 6, 1.0f / 6, 0.0f},
                         k1[4] = {-0.5f, 0.0f, 0.5f, 0.0f};
  static constexpr float k2[4] = {0.5f, -1.0f, 0.5f, 0.0f},
                         k3[4] = {-1.0f / 6, 0.5f, -0.5f, 1.0f / 6};
  for (int k = 0; k < 4; ++k) {
    B[k] = k0[k] + s * (k1[k] + s * (k2[k] + s * k3[k]));
    D[k] = k1[k] + s * (2.0f * k2[k] + s * (3.0f * k3[k]));
  }
  if (lo) {
    B[1] += 2.0f * B[0];
    B[2] -= B[0];
    B[0] = splat(0.0f);
    D[1] += 2.0f * D[0];
    D[2] -= D[0];
    D[0] = splat(0.0f);
  }
  if (hi) {
    B[2] += 2.0f * B[3];
    B[1] -= B[3];
    B[3] = splat(0.0f);
    D[2] += 2.0f * D[3];
    D[1] -= D[3];
    D[3] = splat(0.0f);
  }
}

/// Limit point and derivatives on a regular patch; the control points are shared by all lanes.
PTF_INLINE void eval_limit(const Patch& p, const Pose& pose, vf u, vf v, V3& P, V3& Du, V3& Dv) {
  const vf s = vmin(vmax(u * p.scale - p.u0, splat(0.0f)), splat(1.0f));
  const vf t = vmin(vmax(v * p.scale - p.v0, splat(0.0f)), splat(1.0f));
  vf Bs[4], Ds[4], Bt[4], Dt[4];
  bspline_basis(s, p.boundary & 8, p.boundary & 2, Bs, Ds);
  bspline_basis(t, p.boundary & 1, p.boundary & 4, Bt, Dt);
  const float* x = pose.local_cvs + 64 * static_cast<size_t>(p.regular);
  V3 acc_p{}, acc_du{}, acc_dv{};
  for (int i = 0; i < 4; ++i, x += 16) {
    V3 rp, rd;
    vf* rpc[3] = {&rp.x, &rp.y, &rp.z};
    vf* rdc[3] = {&rd.x, &rd.y, &rd.z};
    for (int c = 0; c < 3; ++c) {
      *rpc[c] = Bs[0] * x[c] + Bs[1] * x[4 + c] + Bs[2] * x[8 + c] + Bs[3] * x[12 + c];
      *rdc[c] = Ds[0] * x[c] + Ds[1] * x[4 + c] + Ds[2] * x[8 + c] + Ds[3] * x[12 + c];
    }
    acc_p.x += Bt[i] * rp.x;
    acc_p.y += Bt[i] * rp.y;
    acc_p.z += Bt[i] * rp.z;
    acc_du.x += Bt[i] * rd.x;
    acc_du.y += Bt[i] * rd.y;
    acc_du.z += Bt[i] * rd.z;
    acc_dv.x += Dt[i] * rp.x;
    acc_dv.y += Dt[i] * rp.y;
    acc_dv.z += Dt[i] * rp.z;
  }
  const float* o = pose.origins + 3 * static_cast<size_t>(p.regular);
  P = {acc_p.x + o[0], acc_p.y + o[1], acc_p.z + o[2]};
  Du = scale(acc_du, splat(p.scale));
  Dv = scale(acc_dv, splat(p.scale));
}

/// Bilinear point and derivatives on a ptex sub-quad of 12 coordinates: its (0,0) corner and the
/// offsets of corners 1, 2, 3 from it (component c of entry k at q[3k + c]); floats shared by all
/// lanes, or vf with each lane's own (the rule of rules::bilinear_from_offsets in scalar_rules.h).
template <class Q>
PTF_INLINE void bilinear(const Q* q, vf u, vf v, V3& C, V3& Cu, V3& Cv) {
  const vf w1 = u * (1.0f - v), w2 = u * v, w3 = (1.0f - u) * v;
  vf* Cc[3] = {&C.x, &C.y, &C.z};
  vf* Cuc[3] = {&Cu.x, &Cu.y, &Cu.z};
  vf* Cvc[3] = {&Cv.x, &Cv.y, &Cv.z};
  for (int c = 0; c < 3; ++c) {
    const Q a = q[c], d1 = q[3 + c], d2 = q[6 + c], d3 = q[9 + c];
    *Cc[c] = a + (w1 * d1 + w2 * d2 + w3 * d3);
    *Cuc[c] = (1.0f - v) * d1 + v * (d2 - d3);
    *Cvc[c] = (1.0f - u) * d3 + u * (d2 - d1);
  }
}

/// The cage on the patch's ptex sub-quad (corners shared by all lanes).
PTF_INLINE void eval_cage(const float* q, vf u, vf v, V3& C, V3& Cu, V3& Cv) {
  bilinear(q, u, v, C, Cu, Cv);
}

/// A group whose lanes lie on different patches: per lane, its patch's parameters, control points
/// and cage corners (lanes on Gregory patches point at zeros; the caller defers them).
struct MixedLanes {
  vf scale, u0, v0;
  vi lo_s, hi_s, lo_t, hi_t;  ///< boundary rows folded per lane
  vi irregular;               ///< lanes on Gregory patches
  const float* cvs[kLanes];
  const float* origin[kLanes];
  const float* corners[kLanes];
};

/// Element `at` of each lane's array.
PTF_INLINE vf lanes_at(const float* const p[kLanes], int at) {
  return vf{p[0][at], p[1][at], p[2][at], p[3][at], p[4][at], p[5][at], p[6][at], p[7][at]};
}

PTF_INLINE MixedLanes mixed_lanes(const Layout& L, const Pose& pose, size_t slot) {
  static const float zeros[64] = {};
  MixedLanes m;
  for (int l = 0; l < kLanes; ++l) {
    const Patch& p = L.patches[L.slot_patch[slot + static_cast<size_t>(l)]];
    m.scale[l] = p.scale;
    m.u0[l] = p.u0;
    m.v0[l] = p.v0;
    m.lo_s[l] = p.boundary & 8 ? -1 : 0;
    m.hi_s[l] = p.boundary & 2 ? -1 : 0;
    m.lo_t[l] = p.boundary & 1 ? -1 : 0;
    m.hi_t[l] = p.boundary & 4 ? -1 : 0;
    m.irregular[l] = p.regular < 0 ? -1 : 0;
    m.cvs[l] = p.regular < 0 ? zeros : pose.local_cvs + 64 * static_cast<size_t>(p.regular);
    m.origin[l] = p.regular < 0 ? zeros : pose.origins + 3 * static_cast<size_t>(p.regular);
    m.corners[l] = pose.corners + 12 * static_cast<size_t>(p.ptex);
  }
  return m;
}

/// bspline_basis with the boundary folds chosen per lane (same operations, same order).
PTF_INLINE void bspline_basis_lanes(vf s, vi lo, vi hi, vf B[4], vf D[4]) {
  bspline_basis(s, false, false, B, D);
  auto fold = [&](vf w[4]) {
    w[1] = select(lo, w[1] + 2.0f * w[0], w[1]);
    w[2] = select(lo, w[2] - w[0], w[2]);
    w[0] = select(lo, splat(0.0f), w[0]);
    w[2] = select(hi, w[2] + 2.0f * w[3], w[2]);
    w[1] = select(hi, w[1] - w[3], w[1]);
    w[3] = select(hi, splat(0.0f), w[3]);
  };
  fold(B);
  fold(D);
}

/// eval_limit for a mixed group: the same tensor product with per-lane control points.
PTF_INLINE void eval_limit_mixed(const MixedLanes& m, vf u, vf v, V3& P, V3& Du, V3& Dv) {
  const vf s = vmin(vmax(u * m.scale - m.u0, splat(0.0f)), splat(1.0f));
  const vf t = vmin(vmax(v * m.scale - m.v0, splat(0.0f)), splat(1.0f));
  vf Bs[4], Ds[4], Bt[4], Dt[4];
  bspline_basis_lanes(s, m.lo_s, m.hi_s, Bs, Ds);
  bspline_basis_lanes(t, m.lo_t, m.hi_t, Bt, Dt);
  auto cv = [&](int k, int c) { return lanes_at(m.cvs, 4 * k + c); };
  V3 acc_p{}, acc_du{}, acc_dv{};
  for (int i = 0; i < 4; ++i) {
    V3 rp, rd;
    vf* rpc[3] = {&rp.x, &rp.y, &rp.z};
    vf* rdc[3] = {&rd.x, &rd.y, &rd.z};
    for (int c = 0; c < 3; ++c) {
      const vf x0 = cv(4 * i, c), x1 = cv(4 * i + 1, c), x2 = cv(4 * i + 2, c),
               x3 = cv(4 * i + 3, c);
      *rpc[c] = Bs[0] * x0 + Bs[1] * x1 + Bs[2] * x2 + Bs[3] * x3;
      *rdc[c] = Ds[0] * x0 + Ds[1] * x1 + Ds[2] * x2 + Ds[3] * x3;
    }
    acc_p.x += Bt[i] * rp.x;
    acc_p.y += Bt[i] * rp.y;
    acc_p.z += Bt[i] * rp.z;
    acc_du.x += Bt[i] * rd.x;
    acc_du.y += Bt[i] * rd.y;
    acc_du.z += Bt[i] * rd.z;
    acc_dv.x += Dt[i] * rp.x;
    acc_dv.y += Dt[i] * rp.y;
    acc_dv.z += Dt[i] * rp.z;
  }
  P = {acc_p.x + lanes_at(m.origin, 0), acc_p.y + lanes_at(m.origin, 1),
       acc_p.z + lanes_at(m.origin, 2)};
  Du = scale(acc_du, m.scale);
  Dv = scale(acc_dv, m.scale);
}

/// eval_cage for a mixed group: per-lane sub-quad corners.
PTF_INLINE void eval_cage_mixed(const MixedLanes& m, vf u, vf v, V3& C, V3& Cu, V3& Cv) {
  vf q[12];
  for (int k = 0; k < 12; ++k) q[k] = lanes_at(m.corners, k);
  bilinear(q, u, v, C, Cu, Cv);
}

/// Limit point and derivatives of a stencil group: weighted sums over its support, relative to
/// the support's first vertex (deform_kernel.h, StencilGroup).
PTF_INLINE void eval_limit_stencil(const Layout& L, const Pose& pose, const StencilGroup& sg, V3& P,
                                   V3& Du, V3& Dv) {
  const int32_t* sv = L.support_vertex + sg.support_begin;
  const float* w = L.stencil_weights + sg.weights;
  const float* x0 = pose.cage + 3 * static_cast<size_t>(sv[0]);
  // Float sums over blocks of kBlock terms, the blocks' totals summed in double: a valence-N
  // support has 2N+8 terms, and one float accumulator over all of them lets rounding grow with
  // N (catmark_pole360: 8.8e-6 of the diagonal under a rigid motion, 1.5e-6 with this).
  constexpr int kBlock = 32;
  double acc[9][kLanes] = {};
  for (int j0 = 1; j0 < sg.size; j0 += kBlock) {
    const int j1 = sg.size - j0 < kBlock ? sg.size : j0 + kBlock;
    V3 p{}, du{}, dv{};
    for (int j = j0; j < j1; ++j, w += static_cast<size_t>(3 * kLanes)) {
      const float* x = pose.cage + 3 * static_cast<size_t>(sv[j]);
      const float dx = x[0] - x0[0], dy = x[1] - x0[1], dz = x[2] - x0[2];
      const vf wp = load(w), wu = load(w + kLanes), wv = load(w + static_cast<size_t>(2 * kLanes));
      p.x += wp * dx;
      p.y += wp * dy;
      p.z += wp * dz;
      du.x += wu * dx;
      du.y += wu * dy;
      du.z += wu * dz;
      dv.x += wv * dx;
      dv.y += wv * dy;
      dv.z += wv * dz;
    }
    const vf part[9] = {p.x, p.y, p.z, du.x, du.y, du.z, dv.x, dv.y, dv.z};
    for (int k = 0; k < 9; ++k)
      for (int l = 0; l < kLanes; ++l) acc[k][l] += part[k][l];
  }
  vf sum[9];
  for (int k = 0; k < 9; ++k)
    for (int l = 0; l < kLanes; ++l) sum[k][l] = static_cast<float>(acc[k][l]);
  P = {sum[0] + x0[0], sum[1] + x0[1], sum[2] + x0[2]};
  Du = {sum[3], sum[4], sum[5]};
  Dv = {sum[6], sum[7], sum[8]};
}

/// A group's limit point and derivatives: from its patch's shared control points, its stencils,
/// or per lane for a mixed group (`lanes` is only read then).
PTF_INLINE void group_limit(const Layout& L, const Pose& pose, const Group& grp,
                            const MixedLanes& lanes, vf u, vf v, V3& P, V3& Du, V3& Dv) {
  if (grp.stencil >= 0)
    eval_limit_stencil(L, pose, L.stencil_groups[grp.stencil], P, Du, Dv);
  else if (grp.patch < 0)
    eval_limit_mixed(lanes, u, v, P, Du, Dv);
  else
    eval_limit(L.patches[grp.patch], pose, u, v, P, Du, Dv);
}

/// A group's cage point and derivatives, likewise (a stencil group's lanes share a ptex face).
PTF_INLINE void group_cage(const Layout& L, const Pose& pose, const Group& grp,
                           const MixedLanes& lanes, vf u, vf v, V3& C, V3& Cu, V3& Cv) {
  if (grp.stencil >= 0)
    eval_cage(pose.corners + 12 * static_cast<size_t>(L.stencil_groups[grp.stencil].ptex), u, v, C,
              Cu, Cv);
  else if (grp.patch < 0)
    eval_cage_mixed(lanes, u, v, C, Cu, Cv);
  else
    eval_cage(pose.corners + 12 * static_cast<size_t>(L.patches[grp.patch].ptex), u, v, C, Cu, Cv);
}

/// out = R(q)^T d for unit quaternions q = (w, x, y, z) per lane (rotate_by_inverse in vec.h).
PTF_INLINE V3 rotate_by_inverse(const vf q[4], const V3& d) {
  const V3 u{-q[1], -q[2], -q[3]};
  V3 t = cross(u, d);
  t = {t.x * 2.0f, t.y * 2.0f, t.z * 2.0f};
  const V3 ut = cross(u, t);
  return {d.x + q[0] * t.x + ut.x, d.y + q[0] * t.y + ut.y, d.z + q[0] * t.z + ut.z};
}

PTF_INLINE V3 apply(const Rot& R, const V3& o) {
  // R[r][c] with columns t, b, n: row r is (t_r, b_r, n_r).
  return {R.t.x * o.x + R.b.x * o.y + R.n.x * o.z, R.t.y * o.x + R.b.y * o.y + R.n.y * o.z,
          R.t.z * o.x + R.b.z * o.y + R.n.z * o.z};
}

/// Lane l's vertex gather: x[3*vertex + c].
PTF_INLINE V3 gather3(const float* x, const int32_t* vertex) {
  V3 r;
  for (int l = 0; l < kLanes; ++l) {
    const float* p = x + 3 * static_cast<size_t>(vertex[l]);
    r.x[l] = p[0];
    r.y[l] = p[1];
    r.z[l] = p[2];
  }
  return r;
}
PTF_INLINE vf gather(const float* x, const int32_t* vertex) {
  vf r;
  for (int l = 0; l < kLanes; ++l) r[l] = x[vertex[l]];
  return r;
}
PTF_INLINE V3 load3(const float* rest, size_t stride, int plane, size_t slot) {
  return {load(rest + plane * stride + slot), load(rest + (plane + 1) * stride + slot),
          load(rest + (plane + 2) * stride + slot)};
}

/// Which frame type each lane of a group takes (its weights t, r): masks of the pure types and
/// whether any lane needs the limit's or the cage's rest planes.
struct LaneTypes {
  vf t;
  vi r_limit, t_limit, t_cage;
  uint32_t limit_lanes = 0, cage_lanes = 0;
  bool any_t_not_cage = false, any_t_not_limit = false;
  /// x_w = lerp(x_l, x_c, t), exact at t = 0 and t = 1.
  PTF_INLINE V3 lerp(const V3& a, const V3& b) const {
    const V3 m{a.x + t * (b.x - a.x), a.y + t * (b.y - a.y), a.z + t * (b.z - a.z)};
    return select3(t_limit, a, select3(t_cage, b, m));
  }
};

/// The LaneTypes of a group's valid lanes with weights t and the masks of their pure values.
PTF_INLINE LaneTypes lane_types(vf t, vi r_limit, vi r_cage, vi t_limit, vi t_cage, vi valid) {
  LaneTypes ty;
  ty.t = t;
  ty.r_limit = r_limit;
  ty.t_limit = t_limit;
  ty.t_cage = t_cage;
  ty.limit_lanes = bits(valid & r_limit);
  ty.cage_lanes = bits(valid & r_cage);
  ty.any_t_not_cage = bits(valid & ~t_cage) != 0;
  ty.any_t_not_limit = bits(valid & ~t_limit) != 0;
  return ty;
}

/// The lanes' skin offsets in their rest frames, R_rest^T (src - x_rest): from the precomputed
/// planes (Layout::bind_offsets) when offsets are measured from the bind-time skin, else from the
/// rest quaternions and origins.
PTF_INLINE V3 rest_offsets(const Layout& L, const Inputs& in, size_t slot, const int32_t* vertex,
                           const LaneTypes& ty) {
  const float* rest = L.rest;
  const size_t S = L.stride;
  if (in.offsets_from_bind) {
    // off = lerp(R_r^T (skin - x_l), R_r^T (skin - x_c), t), both precomputed.
    const float* o = L.bind_offsets;
    auto offsets_of = [&](int plane_l, int plane_c) {
      V3 a{}, b{};
      if (ty.any_t_not_cage) a = load3(o, S, plane_l, slot);
      if (ty.any_t_not_limit) b = load3(o, S, plane_c, slot);
      return ty.lerp(a, b);
    };
    if (ty.cage_lanes == 0) return offsets_of(kOffLL, kOffLC);
    if (ty.limit_lanes == 0) return offsets_of(kOffCL, kOffCC);
    return select3(ty.r_limit, offsets_of(kOffLL, kOffLC), offsets_of(kOffCL, kOffCC));
  }
  vf q[4];
  if (ty.cage_lanes == 0) {
    for (int k = 0; k < 4; ++k) q[k] = load(rest + (kQl + k) * S + slot);
  } else if (ty.limit_lanes == 0) {
    for (int k = 0; k < 4; ++k) q[k] = load(rest + (kQc + k) * S + slot);
  } else {
    for (int k = 0; k < 4; ++k)
      q[k] =
          select(ty.r_limit, load(rest + (kQl + k) * S + slot), load(rest + (kQc + k) * S + slot));
  }
  V3 xl_rest{}, xc_rest{};
  if (ty.any_t_not_cage) xl_rest = load3(rest, S, kXl, slot);
  if (ty.any_t_not_limit) xc_rest = load3(rest, S, kXc, slot);
  const V3 x_rest = ty.lerp(xl_rest, xc_rest);
  const V3 src = gather3(in.offset_src, vertex);
  return rotate_by_inverse(q, V3{src.x - x_rest.x, src.y - x_rest.y, src.z - x_rest.z});
}

/// Blends the deformed positions with the input by strength x influence and writes the lanes of
/// `write` (a lane bit mask).
PTF_INLINE void write_lanes(const Inputs& in, const int32_t* vertex, uint32_t write, vi valid,
                            V3 out) {
  const vf blend = in.influence ? in.strength * gather(in.influence, vertex) : splat(in.strength);
  if (bits(valid & (blend != 1.0f))) {
    const V3 vin = gather3(in.skin, vertex);
    const vi full = blend == 1.0f;
    out = select3(full, out,
                  V3{vin.x + blend * (out.x - vin.x), vin.y + blend * (out.y - vin.y),
                     vin.z + blend * (out.z - vin.z)});
  }
#if defined(__AVX__)
  // Transposed to one (x, y, z, 0) per lane by unpacks and shuffles, each written as 8 + 4 bytes:
  // half the instructions of extracting 24 floats one by one.
  const __m256 x = reinterpret_cast<__m256>(out.x), y = reinterpret_cast<__m256>(out.y),
               z = reinterpret_cast<__m256>(out.z), zero = _mm256_setzero_ps();
  const __m256 xy_lo = _mm256_unpacklo_ps(x, y), xy_hi = _mm256_unpackhi_ps(x, y);
  const __m256 z0_lo = _mm256_unpacklo_ps(z, zero), z0_hi = _mm256_unpackhi_ps(z, zero);
  // Lane l is in the 128-bit half l / 4 of xyz[l % 4].
  const __m256 xyz[4] = {_mm256_shuffle_ps(xy_lo, z0_lo, _MM_SHUFFLE(1, 0, 1, 0)),
                         _mm256_shuffle_ps(xy_lo, z0_lo, _MM_SHUFFLE(3, 2, 3, 2)),
                         _mm256_shuffle_ps(xy_hi, z0_hi, _MM_SHUFFLE(1, 0, 1, 0)),
                         _mm256_shuffle_ps(xy_hi, z0_hi, _MM_SHUFFLE(3, 2, 3, 2))};
  for (int l = 0; l < kLanes; ++l) {
    if (!(write >> l & 1u)) continue;
    const __m128 p = l < 4 ? _mm256_castps256_ps128(xyz[l]) : _mm256_extractf128_ps(xyz[l - 4], 1);
    float* o = in.out + 3 * static_cast<size_t>(vertex[l]);
    _mm_storel_pi(reinterpret_cast<__m64*>(o), p);
    _mm_store_ss(o + 2, _mm_movehl_ps(p, p));
  }
#else
  for (int l = 0; l < kLanes; ++l) {
    if (!(write >> l & 1u)) continue;
    float* o = in.out + 3 * static_cast<size_t>(vertex[l]);
    o[0] = out.x[l];
    o[1] = out.y[l];
    o[2] = out.z[l];
  }
#endif
}

/// The frame type of a group whose lanes all have one pure pair of weights (t, r), or kNone. A
/// pure group's lane masks are constants and what its type does not read is compiled out; a
/// deform with uniform weights (the modifier's usual case: a frame type bound for the whole skin)
/// runs every group so, and one with weight arrays each group whose lanes agree, with the same
/// instructions: equal weights give bit-identical results either way.
enum class Uniform { kNone, kPoly, kLimit, kPolyTranslation };

/// A frame type as a value the dispatch below can pass to a generic lambda.
template <Uniform k>
struct TypeTag {
  static constexpr Uniform value = k;
};

/// Deforms group g with weights t, r (read only for kNone), appending the slots it cannot finish.
template <Uniform kType>
PTF_INLINE void deform_group(const Layout& L, const Pose& pose, const Inputs& in, size_t g, vf t_in,
                             vf r_in, int32_t* deferred, size_t& n_deferred) {
  constexpr bool kPoly = kType == Uniform::kPoly, kLimit = kType == Uniform::kLimit,
                 kAny = kType == Uniform::kNone;
  const vi lane_index = {0, 1, 2, 3, 4, 5, 6, 7};
  const Group& grp = L.groups[g];
  const size_t slot = static_cast<size_t>(kLanes) * g;
  const int32_t* vertex = L.vertex + slot;
  const bool mixed = grp.patch < 0 && grp.stencil < 0;
  const vi valid = lane_index < grp.count;
  if (grp.stencil < 0 && !mixed && L.patches[grp.patch].regular < 0) {
    for (int l = 0; l < grp.count; ++l) deferred[n_deferred++] = static_cast<int32_t>(slot) + l;
    return;
  }
  MixedLanes lanes;
  if (mixed) lanes = mixed_lanes(L, pose, slot);
  const vf t = !kAny            ? splat(kLimit ? 0.0f : 1.0f)
               : in.translation ? gather(in.translation, vertex)
                                : splat(in.uniform_translation);
  const vf r = !kAny         ? splat(kPoly ? 1.0f : 0.0f)
               : in.rotation ? gather(in.rotation, vertex)
                             : splat(in.uniform_rotation);
  const vi r_limit = r == 0.0f, r_cage = r == 1.0f;
  const vi t_limit = t == 0.0f, t_cage = t == 1.0f;
  // Deferred: fractional rotation weights (quaternion blend), lanes on Gregory patches, and
  // lanes that need a limit or cage rotation whose rest rule is a fallback.
  const vi lane_bit = {1, 2, 4, 8, 16, 32, 64, 128};
  const vi nondirect = (lane_bit & static_cast<int32_t>(L.group_nondirect[g])) != 0;
  const vi newell = (lane_bit & static_cast<int32_t>(L.group_cage_newell[g])) != 0;
  vi defer = valid & (~(r_limit | r_cage) | (mixed ? lanes.irregular : vi{}) |
                      (nondirect & r_limit) | (newell & r_cage));
  const vf u = load(L.u + slot), v = load(L.v + slot);

  V3 xl{}, xc{}, Cu{}, Cv{};
  Rot Rl{}, Rc{};
  const bool need_limit = !kPoly && (!kAny || bits(valid & ~defer & (r_limit | ~t_cage)) != 0);
  const bool need_cage_rotation = kPoly || (kAny && bits(valid & ~defer & r_cage) != 0);
  // LIMIT lanes (t = r = 0) read nothing of the cage.
  const bool need_cage =
      !kLimit && (!kAny || need_cage_rotation || bits(valid & ~defer & ~t_limit) != 0);
  if (need_limit) {
    V3 Du, Dv;
    group_limit(L, pose, grp, lanes, u, v, xl, Du, Dv);
    const vi ok = rotation_from_derivatives(Du, Dv, Rl);
    defer |= valid & (kAny ? r_limit : ~vi{}) & ~ok;
  }
  if (need_cage) group_cage(L, pose, grp, lanes, u, v, xc, Cu, Cv);
  if (need_cage_rotation) {
    const vi ok = rotation_from_derivatives(Cu, Cv, Rc);
    defer |= valid & (kAny ? r_cage : ~vi{}) & ~ok;
  }
  const uint32_t defer_bits = bits(defer);
  if ((bits(valid) & ~defer_bits) != 0) {
    V3 moved, x_now;
    if constexpr (!kAny) {
      // One pure type: its rotation, its translation and its precomputed offsets, no masks.
      const Rot& R = kPoly ? Rc : Rl;
      x_now = kLimit ? xl : xc;
      V3 off;
      if (in.offsets_from_bind) {
        off = load3(L.bind_offsets, L.stride, kPoly ? kOffCC : kLimit ? kOffLL : kOffLC, slot);
      } else {
        off = rest_offsets(L, in, slot, vertex,
                           lane_types(t, r_limit, r_cage, t_limit, t_cage, valid));
      }
      moved = apply(R, off);
    } else {
      const Rot R =
          need_cage_rotation
              ? (need_limit ? Rot{select3(r_limit, Rl.t, Rc.t), select3(r_limit, Rl.b, Rc.b),
                                  select3(r_limit, Rl.n, Rc.n)}
                            : Rc)
              : Rl;
      // Rest frame of the lane's type; planes of the other type are only read when a group
      // mixes.
      const LaneTypes ty = lane_types(t, r_limit, r_cage, t_limit, t_cage, valid);
      x_now = ty.lerp(xl, xc);
      const V3 off = rest_offsets(L, in, slot, vertex, ty);
      moved = apply(R, off);
    }
    write_lanes(in, vertex, bits(valid) & ~defer_bits, valid,
                V3{moved.x + x_now.x, moved.y + x_now.y, moved.z + x_now.z});
  }
  for (int l = 0; l < kLanes; ++l)
    if (defer_bits >> l & 1u) deferred[n_deferred++] = static_cast<int32_t>(slot) + l;
}

size_t deform(const Layout& L, const Pose& pose, const Inputs& in, size_t g0, size_t g1,
              int32_t* deferred) {
  size_t n = 0;
  if (!in.translation && !in.rotation) {
    const float t = in.uniform_translation, r = in.uniform_rotation;
    const vf tv = splat(t), rv = splat(r);
    auto run = [&](auto type) {
      for (size_t g = g0; g < g1; ++g)
        deform_group<decltype(type)::value>(L, pose, in, g, tv, rv, deferred, n);
    };
    if (t == 1.0f && r == 1.0f)
      run(TypeTag<Uniform::kPoly>{});
    else if (t == 0.0f && r == 0.0f)
      run(TypeTag<Uniform::kLimit>{});
    else if (t == 1.0f && r == 0.0f)
      run(TypeTag<Uniform::kPolyTranslation>{});
    else
      run(TypeTag<Uniform::kNone>{});
    return n;
  }
  const vi lane_index = {0, 1, 2, 3, 4, 5, 6, 7};
  for (size_t g = g0; g < g1; ++g) {
    const int32_t* vertex = L.vertex + static_cast<size_t>(kLanes) * g;
    const vf t = in.translation ? gather(in.translation, vertex) : splat(in.uniform_translation);
    const vf r = in.rotation ? gather(in.rotation, vertex) : splat(in.uniform_rotation);
    const uint32_t valid = bits(lane_index < L.groups[g].count);
    const uint32_t t1 = bits(t == 1.0f) & valid, r1 = bits(r == 1.0f) & valid;
    const uint32_t t0 = bits(t == 0.0f) & valid, r0 = bits(r == 0.0f) & valid;
    if (t1 == valid && r1 == valid)
      deform_group<Uniform::kPoly>(L, pose, in, g, t, r, deferred, n);
    else if (t0 == valid && r0 == valid)
      deform_group<Uniform::kLimit>(L, pose, in, g, t, r, deferred, n);
    else if (t1 == valid && r0 == valid)
      deform_group<Uniform::kPolyTranslation>(L, pose, in, g, t, r, deferred, n);
    else
      deform_group<Uniform::kNone>(L, pose, in, g, t, r, deferred, n);
  }
  return n;
}

void frames(const Layout& L, const Pose& pose, size_t g0, size_t g1, GroupFrames* out) {
  for (size_t g = g0; g < g1; ++g) {
    const Group& grp = L.groups[g];
    const bool mixed = grp.patch < 0 && grp.stencil < 0;
    if (grp.stencil < 0 && !mixed && L.patches[grp.patch].regular < 0) continue;
    const size_t slot = static_cast<size_t>(kLanes) * g;
    const vf u = load(L.u + slot), v = load(L.v + slot);
    V3 P, Du, Dv, C, Cu, Cv;
    Rot Rl, Rc;
    MixedLanes lanes;
    if (mixed) lanes = mixed_lanes(L, pose, slot);
    group_limit(L, pose, grp, lanes, u, v, P, Du, Dv);
    vi okl = rotation_from_derivatives(Du, Dv, Rl);
    if (mixed) okl &= ~lanes.irregular;  // Gregory lanes: the scalar path
    group_cage(L, pose, grp, lanes, u, v, C, Cu, Cv);
    const vi okc = rotation_from_derivatives(Cu, Cv, Rc);
    GroupFrames& f = out[g - g0];
    const auto put_rot = [](const Rot& R, float dst[9][kLanes]) {
      const V3* cols[3] = {&R.t, &R.b, &R.n};
      for (int c = 0; c < 3; ++c) {
        store(dst[0 + c], cols[c]->x);
        store(dst[3 + c], cols[c]->y);
        store(dst[6 + c], cols[c]->z);
      }
    };
    put_rot(Rl, f.Rl);
    put_rot(Rc, f.Rc);
    store(f.xl[0], P.x);
    store(f.xl[1], P.y);
    store(f.xl[2], P.z);
    store(f.xc[0], C.x);
    store(f.xc[1], C.y);
    store(f.xc[2], C.z);
    f.limit_ok = bits(okl);
    f.cage_ok = bits(okc);
  }
}

/// The lanes whose derivatives define a plane, by this kernel's rule (deform_kernel.h, PlaneFn).
uint32_t planes(const float Du[3][kLanes], const float Dv[3][kLanes]) {
  const V3 du = {load(Du[0]), load(Du[1]), load(Du[2])};
  const V3 dv = {load(Dv[0]), load(Dv[1]), load(Dv[2])};
  Rot R;
  return bits(rotation_from_derivatives(du, dv, R));
}

}  // namespace

const Kernel kernel = {&deform, &frames, &planes, PTF_KERNEL_ISA};

}  // namespace ptf::kernel::PTF_KERNEL_NS
