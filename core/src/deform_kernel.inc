// The vectorised deform kernel, included by deform_kernel_<isa>.cpp with PTF_KERNEL_NS set
// (deform_kernel.h has the contract). Each including file is compiled for its own ISA, so nothing
// here may have external linkage except the namespace's `kernel`: an inline function shared by two
// ISAs' objects could be resolved by the linker to the wrong one. Hence no std:: algorithms and no
// shared headers with inline code, only builtins and the intrinsics' static inline functions.
//
// Lanes are eight floats (GCC/Clang vector extensions); the compiler lowers them to one AVX
// register or two SSE ones; with PTF_KERNEL_PAIRS (the x86-64-v4 build) sixteen for a pair of
// groups, one AVX-512 register. The arithmetic per lane mirrors the per-vertex path in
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

/// W floats and W lane masks: one group (W = kLanes), or, in the kernel built with
/// PTF_KERNEL_PAIRS, two consecutive groups on one patch side by side (W = 2 kLanes, one AVX-512
/// register). Every helper below is written once for both: a lane computes the same operations in
/// the same order whatever W is.
template <int W>
struct Lanes;
template <>
struct Lanes<8> {
  typedef float F __attribute__((vector_size(32)));
  typedef int32_t I __attribute__((vector_size(32)));
};
template <>
struct Lanes<16> {
  typedef float F __attribute__((vector_size(64)));
  typedef int32_t I __attribute__((vector_size(64)));
};
typedef Lanes<kLanes>::F vf;
typedef Lanes<kLanes>::I vi;
/// The lane count of a float vector type.
template <class F>
constexpr int width_of = static_cast<int>(sizeof(F) / sizeof(float));
/// The mask type of a float vector type.
template <class F>
using MaskOf = typename Lanes<width_of<F>>::I;

template <class F>
PTF_INLINE F load(const float* p) {
  F v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
template <class F>
PTF_INLINE void store(float* p, F v) {
  std::memcpy(p, &v, sizeof v);
}
template <class F>
PTF_INLINE F splat(float x) {
  return F{} + x;
}
template <class F, class I>
PTF_INLINE F select(I mask, F a, F b) {
  return reinterpret_cast<F>((reinterpret_cast<I>(a) & mask) | (reinterpret_cast<I>(b) & ~mask));
}
template <class F>
PTF_INLINE F vmin(F a, F b) {
  return select(a < b, a, b);
}
template <class F>
PTF_INLINE F vmax(F a, F b) {
  return select(a > b, a, b);
}
/// The low and high kLanes lanes of a pair's vector.
template <class V, class H>
PTF_INLINE void halves(const V& v, H& lo, H& hi) {
  static_assert(sizeof(V) == 2 * sizeof(H), "halves of a pair");
  std::memcpy(&lo, &v, sizeof lo);
  std::memcpy(&hi, reinterpret_cast<const char*>(&v) + sizeof lo, sizeof hi);
}
/// Lane bit l set where lane l of `mask` is set. Every mask here is a comparison's result or a
/// combination of them (each lane all ones or zero), so its sign bits are its lanes: one movemask
/// (a loop over the lanes extracted each one, a fifth of the kernel's time on a regular cage).
PTF_INLINE uint32_t bits(Lanes<8>::I mask) {
#if defined(__AVX__)
  return static_cast<uint32_t>(_mm256_movemask_ps(reinterpret_cast<__m256>(mask)));
#elif defined(__SSE__)
  __m128 lo, hi;
  std::memcpy(&lo, &mask, 16);
  std::memcpy(&hi, reinterpret_cast<const char*>(&mask) + 16, 16);
  return static_cast<uint32_t>(_mm_movemask_ps(lo) | _mm_movemask_ps(hi) << 4);
#else
  uint32_t m = 0;
  for (int l = 0; l < 8; ++l) m |= (mask[l] ? 1u : 0u) << l;
  return m;
#endif
}
#if defined(PTF_KERNEL_PAIRS)
PTF_INLINE uint32_t bits(Lanes<16>::I mask) {
#if defined(__AVX512DQ__)
  return static_cast<uint32_t>(_mm512_movepi32_mask(reinterpret_cast<__m512i>(mask)));
#else
  Lanes<8>::I lo, hi;
  halves(mask, lo, hi);
  return bits(lo) | bits(hi) << 8;
#endif
}
#endif

/// IEEE square root per lane (exactly rounded, like std::sqrt).
PTF_INLINE Lanes<8>::F vsqrt(Lanes<8>::F x) {
#if defined(__AVX__)
  return reinterpret_cast<vf>(_mm256_sqrt_ps(reinterpret_cast<__m256>(x)));
#elif defined(__SSE__)
  __m128 lo, hi;
  std::memcpy(&lo, &x, 16);
  std::memcpy(&hi, reinterpret_cast<const char*>(&x) + 16, 16);
  lo = _mm_sqrt_ps(lo);
  hi = _mm_sqrt_ps(hi);
  Lanes<8>::F r;
  std::memcpy(&r, &lo, 16);
  std::memcpy(reinterpret_cast<char*>(&r) + 16, &hi, 16);
  return r;
#else
  Lanes<8>::F r;
  for (int l = 0; l < 8; ++l) r[l] = __builtin_sqrtf(x[l]);
  return r;
#endif
}

/// 1 / sqrt(x) per lane, x > 0. With AVX-512: VRSQRT14 (an estimate within 2^-14, the same on
/// every AVX-512 CPU) and one Newton step, within about 1e-7 (float rounding); the divider
/// (square root, then division) otherwise. Either way one function for both kernels' frames and
/// rest frames, so the rest pose gives back its input.
PTF_INLINE Lanes<8>::F inverse_sqrt(Lanes<8>::F x) {
#if defined(PTF_KERNEL_PAIRS)
  const Lanes<8>::F y =
      reinterpret_cast<Lanes<8>::F>(_mm256_rsqrt14_ps(reinterpret_cast<__m256>(x)));
  return y * (1.5f - 0.5f * x * y * y);
#else
  return 1.0f / vsqrt(x);
#endif
}
#if defined(PTF_KERNEL_PAIRS)
PTF_INLINE Lanes<16>::F inverse_sqrt(Lanes<16>::F x) {
  const Lanes<16>::F y = reinterpret_cast<Lanes<16>::F>(
      _mm512_maskz_rsqrt14_ps(static_cast<__mmask16>(0xffff), reinterpret_cast<__m512>(x)));
  return y * (1.5f - 0.5f * x * y * y);
}
#endif

template <class F>
struct V3T {
  F x, y, z;
};
using V3 = V3T<vf>;
template <class F>
PTF_INLINE V3T<F> cross(const V3T<F>& a, const V3T<F>& b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
template <class F>
PTF_INLINE F dot(const V3T<F>& a, const V3T<F>& b) {
  return a.x * b.x + a.y * b.y + a.z * b.z;
}
template <class F>
PTF_INLINE V3T<F> scale(const V3T<F>& a, F s) {
  return {a.x * s, a.y * s, a.z * s};
}
template <class F>
PTF_INLINE V3T<F> select3(MaskOf<F> m, const V3T<F>& a, const V3T<F>& b) {
  return {select(m, a.x, b.x), select(m, a.y, b.y), select(m, a.z, b.z)};
}

/// A rotation as its three columns: tangent, bitangent, normal.
template <class F>
struct RotT {
  V3T<F> t, b, n;
};

/// Frame from first derivatives, lane by lane (rules::rotation_from_derivatives in
/// scalar_rules.h); returns the lanes whose derivatives define a plane.
template <class F>
PTF_INLINE MaskOf<F> rotation_from_derivatives(const V3T<F>& Du, const V3T<F>& Dv, RotT<F>& R) {
  const V3T<F> N = cross(Du, Dv);
  const F lu2 = dot(Du, Du), lv2 = dot(Dv, Dv), ln2 = dot(N, N);
  const MaskOf<F> ok =
      (lu2 > rules::kMinLength2) & (lv2 > rules::kMinLength2) & (ln2 > rules::kMinSin2 * lu2 * lv2);
  // Degenerate lanes get harmless values (they are recomputed by the scalar path).
  const F inv_n = inverse_sqrt(select(ok, ln2, splat<F>(1.0f)));
  const F inv_t = inverse_sqrt(select(ok, lu2, splat<F>(1.0f)));
  R.n = scale(N, inv_n);
  R.t = scale(Du, inv_t);
  R.b = cross(R.n, R.t);
  return ok;
}

/// Uniform cubic B-spline basis and derivative at s with boundary phantom points folded in.
template <class F>
PTF_INLINE void bspline_basis(F s, bool lo, bool hi, F B[4], F D[4]) {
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
    B[0] = splat<F>(0.0f);
    D[1] += 2.0f * D[0];
    D[2] -= D[0];
    D[0] = splat<F>(0.0f);
  }
  if (hi) {
    B[2] += 2.0f * B[3];
    B[1] -= B[3];
    B[3] = splat<F>(0.0f);
    D[2] += 2.0f * D[3];
    D[1] -= D[3];
    D[3] = splat<F>(0.0f);
  }
}

/// The bicubic tensor product of a patch's 16 control points with the basis weights along s (B,
/// D) and t: acc_p = sum Bt Bs x, acc_du = sum Bt Ds x, acc_dv = sum Dt Bs x, relative to the
/// first point. cv(k, c) is coordinate c of point k for every lane (a float where the lanes
/// share a patch); one body for every kind of group, so a lane computes the same operations in
/// the same order whichever group it is in.
template <class F, class CV>
PTF_INLINE void tensor_product(const F Bs[4], const F Ds[4], const F Bt[4], const F Dt[4],
                               const CV& cv, V3T<F>& acc_p, V3T<F>& acc_du, V3T<F>& acc_dv) {
  acc_p = acc_du = acc_dv = V3T<F>{};
  for (int i = 0; i < 4; ++i) {
    V3T<F> rp, rd;
    F* rpc[3] = {&rp.x, &rp.y, &rp.z};
    F* rdc[3] = {&rd.x, &rd.y, &rd.z};
    for (int c = 0; c < 3; ++c) {
      const auto x0 = cv(4 * i, c), x1 = cv(4 * i + 1, c), x2 = cv(4 * i + 2, c),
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
}

/// tensor_product's points of one patch shared by every lane: scalars, which the multiplies
/// broadcast from memory (splatted into vectors first, a frame took 5 % longer).
struct SharedPoints {
  const float* x;
  PTF_INLINE float operator()(int k, int c) const { return x[4 * k + c]; }
};

/// Limit point and derivatives on a regular patch; the control points are shared by all lanes.
template <class F>
PTF_INLINE void eval_limit(const Patch& p, const Pose& pose, F u, F v, V3T<F>& P, V3T<F>& Du,
                           V3T<F>& Dv) {
  const F s = vmin(vmax(u * p.scale - p.u0, splat<F>(0.0f)), splat<F>(1.0f));
  const F t = vmin(vmax(v * p.scale - p.v0, splat<F>(0.0f)), splat<F>(1.0f));
  F Bs[4], Ds[4], Bt[4], Dt[4];
  bspline_basis(s, p.boundary & 8, p.boundary & 2, Bs, Ds);
  bspline_basis(t, p.boundary & 1, p.boundary & 4, Bt, Dt);
  const float* x = pose.local_cvs + 64 * static_cast<size_t>(p.regular);
  V3T<F> acc_p, acc_du, acc_dv;
  tensor_product(Bs, Ds, Bt, Dt, SharedPoints{x}, acc_p, acc_du, acc_dv);
  const float* o = pose.origins + 3 * static_cast<size_t>(p.regular);
  P = {acc_p.x + o[0], acc_p.y + o[1], acc_p.z + o[2]};
  Du = scale(acc_du, splat<F>(p.scale));
  Dv = scale(acc_dv, splat<F>(p.scale));
}

/// Bilinear point and derivatives on a ptex sub-quad of 12 coordinates: its (0,0) corner and the
/// offsets of corners 1, 2, 3 from it (component c of entry k at q[3k + c]); floats shared by all
/// lanes, or vf with each lane's own (the rule of rules::bilinear_from_offsets in scalar_rules.h).
template <class Q, class F>
PTF_INLINE void bilinear(const Q* q, F u, F v, V3T<F>& C, V3T<F>& Cu, V3T<F>& Cv) {
  const F w1 = u * (1.0f - v), w2 = u * v, w3 = (1.0f - u) * v;
  F* Cc[3] = {&C.x, &C.y, &C.z};
  F* Cuc[3] = {&Cu.x, &Cu.y, &Cu.z};
  F* Cvc[3] = {&Cv.x, &Cv.y, &Cv.z};
  for (int c = 0; c < 3; ++c) {
    const Q a = q[c], d1 = q[3 + c], d2 = q[6 + c], d3 = q[9 + c];
    *Cc[c] = a + (w1 * d1 + w2 * d2 + w3 * d3);
    *Cuc[c] = (1.0f - v) * d1 + v * (d2 - d3);
    *Cvc[c] = (1.0f - u) * d3 + u * (d2 - d1);
  }
}

/// The cage on the patch's ptex sub-quad (corners shared by all lanes).
template <class F>
PTF_INLINE void eval_cage(const float* q, F u, F v, V3T<F>& C, V3T<F>& Cu, V3T<F>& Cv) {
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
    m.corners[l] = pose.corners + 12 * static_cast<size_t>(p.quad);
  }
  return m;
}

/// bspline_basis with the boundary folds chosen per lane (same operations, same order).
template <class F, class I = MaskOf<F>>
PTF_INLINE void bspline_basis_lanes(F s, I lo, I hi, F B[4], F D[4]) {
  bspline_basis(s, false, false, B, D);
  auto fold = [&](F w[4]) {
    w[1] = select(lo, w[1] + 2.0f * w[0], w[1]);
    w[2] = select(lo, w[2] - w[0], w[2]);
    w[0] = select(lo, splat<F>(0.0f), w[0]);
    w[2] = select(hi, w[2] + 2.0f * w[3], w[2]);
    w[1] = select(hi, w[1] - w[3], w[1]);
    w[3] = select(hi, splat<F>(0.0f), w[3]);
  };
  fold(B);
  fold(D);
}

/// eval_limit for a mixed group: the same tensor product with per-lane control points.
PTF_INLINE void eval_limit_mixed(const MixedLanes& m, vf u, vf v, V3& P, V3& Du, V3& Dv) {
  const vf s = vmin(vmax(u * m.scale - m.u0, splat<vf>(0.0f)), splat<vf>(1.0f));
  const vf t = vmin(vmax(v * m.scale - m.v0, splat<vf>(0.0f)), splat<vf>(1.0f));
  vf Bs[4], Ds[4], Bt[4], Dt[4];
  bspline_basis_lanes(s, m.lo_s, m.hi_s, Bs, Ds);
  bspline_basis_lanes(t, m.lo_t, m.hi_t, Bt, Dt);
  V3 acc_p, acc_du, acc_dv;
  tensor_product(
      Bs, Ds, Bt, Dt, [&](int k, int c) { return lanes_at(m.cvs, 4 * k + c); }, acc_p, acc_du,
      acc_dv);
  P = {acc_p.x + lanes_at(m.origin, 0), acc_p.y + lanes_at(m.origin, 1),
       acc_p.z + lanes_at(m.origin, 2)};
  Du = scale(acc_du, m.scale);
  Dv = scale(acc_dv, m.scale);
}

/// eval_cage with each lane's own sub-quad corners.
PTF_INLINE void eval_cage_per_lane(const float* const corners[kLanes], vf u, vf v, V3& C, V3& Cu,
                                   V3& Cv) {
  vf q[12];
  for (int k = 0; k < 12; ++k) q[k] = lanes_at(corners, k);
  bilinear(q, u, v, C, Cu, Cv);
}

/// eval_cage for a mixed group: per-lane sub-quad corners.
PTF_INLINE void eval_cage_mixed(const MixedLanes& m, vf u, vf v, V3& C, V3& Cu, V3& Cv) {
  eval_cage_per_lane(m.corners, u, v, C, Cu, Cv);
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
  // A support of one block (most: 2N+8 terms up to valence 12) needs no double at all: its float
  // sums are the result, bit for bit what the double totals of one block give.
  constexpr int kBlock = 32;
  typedef double vd __attribute__((vector_size(8 * kLanes)));
  vf sum[9] = {};
  vd acc[9];
  bool wide = false;  // more than one block: the totals in acc
  for (int j0 = 1; j0 < sg.size; j0 += kBlock) {
    const int j1 = sg.size - j0 < kBlock ? sg.size : j0 + kBlock;
    V3 p{}, du{}, dv{};
    for (int j = j0; j < j1; ++j, w += static_cast<size_t>(3 * kLanes)) {
      const float* x = pose.cage + 3 * static_cast<size_t>(sv[j]);
      const float dx = x[0] - x0[0], dy = x[1] - x0[1], dz = x[2] - x0[2];
      const vf wp = load<vf>(w), wu = load<vf>(w + kLanes),
               wv = load<vf>(w + static_cast<size_t>(2 * kLanes));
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
    if (j0 == 1) {
      for (int k = 0; k < 9; ++k) sum[k] = part[k];
      continue;
    }
    if (!wide)
      for (int k = 0; k < 9; ++k) acc[k] = __builtin_convertvector(sum[k], vd);
    wide = true;
    for (int k = 0; k < 9; ++k) acc[k] += __builtin_convertvector(part[k], vd);
  }
  if (wide)
    for (int k = 0; k < 9; ++k) sum[k] = __builtin_convertvector(acc[k], vf);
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

/// eval_cage for a stencil group over several ptex faces: each lane's sub-quad, from its patch.
PTF_INLINE void eval_cage_lanes(const Layout& L, const Pose& pose, size_t slot, vf u, vf v, V3& C,
                                V3& Cu, V3& Cv) {
  const float* corners[kLanes];
  for (int l = 0; l < kLanes; ++l)
    corners[l] =
        pose.corners +
        12 * static_cast<size_t>(L.patches[L.slot_patch[slot + static_cast<size_t>(l)]].quad);
  eval_cage_per_lane(corners, u, v, C, Cu, Cv);
}

/// A group's cage point and derivatives, likewise (a stencil group's lanes share a ptex face, or
/// each reads its own: StencilGroup::quad). `slot` is the group's first.
PTF_INLINE void group_cage(const Layout& L, const Pose& pose, const Group& grp,
                           const MixedLanes& lanes, size_t slot, vf u, vf v, V3& C, V3& Cu,
                           V3& Cv) {
  if (grp.stencil >= 0) {
    const int quad = L.stencil_groups[grp.stencil].quad;
    if (quad >= 0)
      eval_cage(pose.corners + 12 * static_cast<size_t>(quad), u, v, C, Cu, Cv);
    else
      eval_cage_lanes(L, pose, slot, u, v, C, Cu, Cv);
  } else if (grp.patch < 0)
    eval_cage_mixed(lanes, u, v, C, Cu, Cv);
  else
    eval_cage(pose.corners + 12 * static_cast<size_t>(L.patches[grp.patch].quad), u, v, C, Cu, Cv);
}

/// out = R(q)^T d for unit quaternions q = (w, x, y, z) per lane (rotate_by_inverse in vec.h).
template <class F>
PTF_INLINE V3T<F> rotate_by_inverse(const F q[4], const V3T<F>& d) {
  const V3T<F> u{-q[1], -q[2], -q[3]};
  V3T<F> t = cross(u, d);
  t = {t.x * 2.0f, t.y * 2.0f, t.z * 2.0f};
  const V3T<F> ut = cross(u, t);
  return {d.x + q[0] * t.x + ut.x, d.y + q[0] * t.y + ut.y, d.z + q[0] * t.z + ut.z};
}

template <class F>
PTF_INLINE V3T<F> apply(const RotT<F>& R, const V3T<F>& o) {
  // R[r][c] with columns t, b, n: row r is (t_r, b_r, n_r).
  return {R.t.x * o.x + R.b.x * o.y + R.n.x * o.z, R.t.y * o.x + R.b.y * o.y + R.n.y * o.z,
          R.t.z * o.x + R.b.z * o.y + R.n.z * o.z};
}

/// Lane l's vertex gather: x[3*vertex + c].
template <class F>
PTF_INLINE V3T<F> gather3(const float* x, const int32_t* vertex) {
  V3T<F> r;
  for (int l = 0; l < width_of<F>; ++l) {
    const float* p = x + 3 * static_cast<size_t>(vertex[l]);
    r.x[l] = p[0];
    r.y[l] = p[1];
    r.z[l] = p[2];
  }
  return r;
}
template <class F>
PTF_INLINE F gather(const float* x, const int32_t* vertex) {
  F r;
  for (int l = 0; l < width_of<F>; ++l) r[l] = x[vertex[l]];
  return r;
}
template <class F>
PTF_INLINE V3T<F> load3(const float* rest, size_t stride, int plane, size_t slot) {
  return {load<F>(rest + plane * stride + slot), load<F>(rest + (plane + 1) * stride + slot),
          load<F>(rest + (plane + 2) * stride + slot)};
}

/// Which frame type each lane of a group takes (its weights t, r): masks of the pure types and
/// whether any lane needs the limit's or the cage's rest planes.
template <class F>
struct LaneTypes {
  F t;
  MaskOf<F> r_limit, t_limit, t_cage;
  uint32_t limit_lanes = 0, cage_lanes = 0;
  bool any_t_not_cage = false, any_t_not_limit = false;
  /// x_w = lerp(x_l, x_c, t), exact at t = 0 and t = 1.
  PTF_INLINE V3T<F> lerp(const V3T<F>& a, const V3T<F>& b) const {
    const V3T<F> m{a.x + t * (b.x - a.x), a.y + t * (b.y - a.y), a.z + t * (b.z - a.z)};
    return select3(t_limit, a, select3(t_cage, b, m));
  }
};

/// The LaneTypes of a group's valid lanes with weights t and the masks of their pure values.
template <class F, class I = MaskOf<F>>
PTF_INLINE LaneTypes<F> lane_types(F t, I r_limit, I r_cage, I t_limit, I t_cage, I valid) {
  LaneTypes<F> ty;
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
template <class F>
PTF_INLINE V3T<F> rest_offsets(const Layout& L, const Inputs& in, size_t slot,
                               const int32_t* vertex, const LaneTypes<F>& ty) {
  const float* rest = L.rest;
  const size_t S = L.stride;
  if (in.offsets_from_bind) {
    // off = lerp(R_r^T (skin - x_l), R_r^T (skin - x_c), t), both precomputed.
    const float* o = L.bind_offsets;
    auto offsets_of = [&](int plane_l, int plane_c) {
      V3T<F> a{}, b{};
      if (ty.any_t_not_cage) a = load3<F>(o, S, plane_l, slot);
      if (ty.any_t_not_limit) b = load3<F>(o, S, plane_c, slot);
      return ty.lerp(a, b);
    };
    if (ty.cage_lanes == 0) return offsets_of(kOffLL, kOffLC);
    if (ty.limit_lanes == 0) return offsets_of(kOffCL, kOffCC);
    return select3(ty.r_limit, offsets_of(kOffLL, kOffLC), offsets_of(kOffCL, kOffCC));
  }
  F q[4];
  if (ty.cage_lanes == 0) {
    for (int k = 0; k < 4; ++k) q[k] = load<F>(rest + (kQl + k) * S + slot);
  } else if (ty.limit_lanes == 0) {
    for (int k = 0; k < 4; ++k) q[k] = load<F>(rest + (kQc + k) * S + slot);
  } else {
    for (int k = 0; k < 4; ++k)
      q[k] = select(ty.r_limit, load<F>(rest + (kQl + k) * S + slot),
                    load<F>(rest + (kQc + k) * S + slot));
  }
  V3T<F> xl_rest{}, xc_rest{};
  if (ty.any_t_not_cage) xl_rest = load3<F>(rest, S, kXl, slot);
  if (ty.any_t_not_limit) xc_rest = load3<F>(rest, S, kXc, slot);
  const V3T<F> x_rest = ty.lerp(xl_rest, xc_rest);
  const V3T<F> src = gather3<F>(in.offset_src, vertex);
  return rotate_by_inverse(q, V3T<F>{src.x - x_rest.x, src.y - x_rest.y, src.z - x_rest.z});
}

/// Blends the deformed positions with the input by strength x influence and writes the lanes of
/// `write` (a lane bit mask).
PTF_INLINE void write_lanes(const Inputs& in, const int32_t* vertex, uint32_t write, vi valid,
                            V3 out) {
  const vf blend =
      in.influence ? in.strength * gather<vf>(in.influence, vertex) : splat<vf>(in.strength);
  if (bits(valid & (blend != 1.0f))) {
    const V3 vin = gather3<vf>(in.skin, vertex);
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

#if defined(PTF_KERNEL_PAIRS)
/// write_lanes for a pair: each group's half as above (the same operations per lane).
PTF_INLINE void write_lanes(const Inputs& in, const int32_t* vertex, uint32_t write,
                            Lanes<2 * kLanes>::I valid, const V3T<Lanes<2 * kLanes>::F>& out) {
  vi valid_lo, valid_hi;
  halves(valid, valid_lo, valid_hi);
  V3 lo, hi;
  halves(out.x, lo.x, hi.x);
  halves(out.y, lo.y, hi.y);
  halves(out.z, lo.z, hi.z);
  constexpr uint32_t kHalf = (1u << kLanes) - 1;
  write_lanes(in, vertex, write & kHalf, valid_lo, lo);
  write_lanes(in, vertex + kLanes, write >> kLanes & kHalf, valid_hi, hi);
}
#endif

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

/// The pure frame type of the `valid` lanes (a lane bit mask) with weights t, r, or kNone.
template <class F>
PTF_INLINE Uniform pure_type(F t, F r, uint32_t valid) {
  const uint32_t t1 = bits(t == 1.0f) & valid, r1 = bits(r == 1.0f) & valid;
  const uint32_t t0 = bits(t == 0.0f) & valid, r0 = bits(r == 0.0f) & valid;
  if (t1 == valid && r1 == valid) return Uniform::kPoly;
  if (t0 == valid && r0 == valid) return Uniform::kLimit;
  if (t1 == valid && r0 == valid) return Uniform::kPolyTranslation;
  return Uniform::kNone;
}

/// Lane l's index l.
template <class I>
PTF_INLINE I lane_indices() {
  I r;
  for (int l = 0; l < static_cast<int>(sizeof(I) / sizeof(int32_t)); ++l) r[l] = l;
  return r;
}

#if defined(PTF_KERNEL_PAIRS)
using F2 = Lanes<2 * kLanes>::F;
using I2 = Lanes<2 * kLanes>::I;

/// a in the low kLanes lanes, b in the high ones.
PTF_INLINE F2 halves_of(float a, float b) {
  return reinterpret_cast<F2>(
      _mm512_mask_broadcastss_ps(_mm512_set1_ps(a), static_cast<__mmask16>(0xff00), _mm_set_ss(b)));
}
/// The lanes of a pair's second group.
PTF_INLINE I2 high_half() {
  return lane_indices<I2>() >= kLanes;
}

/// eval_limit for a pair of groups on two regular patches a (low lanes) and b (high lanes): the
/// same tensor product, each half with its own patch's parameters and control points (two
/// broadcasts per point where one patch takes one).
PTF_INLINE void eval_limit_two(const Patch& a, const Patch& b, const Pose& pose, F2 u, F2 v,
                               V3T<F2>& P, V3T<F2>& Du, V3T<F2>& Dv) {
  const F2 sc = halves_of(a.scale, b.scale);
  const F2 s = vmin(vmax(u * sc - halves_of(a.u0, b.u0), splat<F2>(0.0f)), splat<F2>(1.0f));
  const F2 t = vmin(vmax(v * sc - halves_of(a.v0, b.v0), splat<F2>(0.0f)), splat<F2>(1.0f));
  F2 Bs[4], Ds[4], Bt[4], Dt[4];
  if (a.boundary == b.boundary) {
    bspline_basis(s, a.boundary & 8, a.boundary & 2, Bs, Ds);
    bspline_basis(t, a.boundary & 1, a.boundary & 4, Bt, Dt);
  } else {
    const I2 high = high_half();
    auto rows = [&](int bit) {
      return select(high, I2{} + ((b.boundary & bit) ? -1 : 0),
                    I2{} + ((a.boundary & bit) ? -1 : 0));
    };
    bspline_basis_lanes(s, rows(8), rows(2), Bs, Ds);
    bspline_basis_lanes(t, rows(1), rows(4), Bt, Dt);
  }
  const float* xa = pose.local_cvs + 64 * static_cast<size_t>(a.regular);
  const float* xb = pose.local_cvs + 64 * static_cast<size_t>(b.regular);
  V3T<F2> acc_p, acc_du, acc_dv;
  tensor_product(
      Bs, Ds, Bt, Dt, [&](int k, int c) { return halves_of(xa[4 * k + c], xb[4 * k + c]); }, acc_p,
      acc_du, acc_dv);
  const float* oa = pose.origins + 3 * static_cast<size_t>(a.regular);
  const float* ob = pose.origins + 3 * static_cast<size_t>(b.regular);
  P = {acc_p.x + halves_of(oa[0], ob[0]), acc_p.y + halves_of(oa[1], ob[1]),
       acc_p.z + halves_of(oa[2], ob[2])};
  Du = scale(acc_du, sc);
  Dv = scale(acc_dv, sc);
}

/// A pair's limit point and derivatives (groups g, g + 1: pairs_with_next): one regular patch's
/// shared control points, or two patches' (a patch's odd group out with the next one's).
PTF_INLINE void pair_limit(const Layout& L, const Pose& pose, size_t g, F2 u, F2 v, V3T<F2>& P,
                           V3T<F2>& Du, V3T<F2>& Dv) {
  const int pa = L.groups[g].patch, pb = L.groups[g + 1].patch;
  if (pa == pb)
    eval_limit(L.patches[pa], pose, u, v, P, Du, Dv);
  else
    eval_limit_two(L.patches[pa], L.patches[pb], pose, u, v, P, Du, Dv);
}

/// A pair's cage point and derivatives: its patch's sub-quad, or each group's own.
PTF_INLINE void pair_cage(const Layout& L, const Pose& pose, size_t g, F2 u, F2 v, V3T<F2>& C,
                          V3T<F2>& Cu, V3T<F2>& Cv) {
  const int qa = L.patches[L.groups[g].patch].quad, qb = L.patches[L.groups[g + 1].patch].quad;
  const float* a = pose.corners + 12 * static_cast<size_t>(qa);
  if (qa == qb) {
    eval_cage(a, u, v, C, Cu, Cv);
    return;
  }
  const float* b = pose.corners + 12 * static_cast<size_t>(qb);
  F2 q[12];
  for (int k = 0; k < 12; ++k) q[k] = halves_of(a[k], b[k]);
  bilinear(q, u, v, C, Cu, Cv);
}
#endif

/// Deforms group g (W = kLanes), or the pair of groups g, g + 1 (W = 2 kLanes: both on one
/// regular patch, one pure frame type, pairs_with_next), with weights t, r (read only for kNone),
/// appending the slots it cannot finish.
template <Uniform kType, int W = kLanes>
PTF_INLINE void deform_group(const Layout& L, const Pose& pose, const Inputs& in, size_t g,
                             typename Lanes<W>::F t_in, typename Lanes<W>::F r_in,
                             int32_t* deferred, size_t& n_deferred) {
  using F = typename Lanes<W>::F;
  using I = typename Lanes<W>::I;
  constexpr bool kPair = W == 2 * kLanes;
  static_assert(W == kLanes || (kPair && kType != Uniform::kNone), "pairs have one frame type");
  constexpr bool kPoly = kType == Uniform::kPoly, kLimit = kType == Uniform::kLimit,
                 kAny = kType == Uniform::kNone;
  const I lane_index = lane_indices<I>();
  const Group& grp = L.groups[g];
  const size_t slot = static_cast<size_t>(kLanes) * g;
  const int32_t* vertex = L.vertex + slot;
  const bool mixed = !kPair && grp.patch < 0 && grp.stencil < 0;
  // Lane l is valid below this: the group's count, in a pair each half's own (two broadcasts and
  // a blend; written lane by lane, it was 6 % of a pair's time).
  I lanes_below = I{} + grp.count;
  if constexpr (kPair)
    lanes_below = select(lane_index < kLanes, lanes_below, I{} + (kLanes + L.groups[g + 1].count));
  uint32_t nondirect_bits = L.group_nondirect[g], newell_bits = L.group_cage_newell[g];
  if constexpr (kPair) {
    nondirect_bits |= static_cast<uint32_t>(L.group_nondirect[g + 1]) << kLanes;
    newell_bits |= static_cast<uint32_t>(L.group_cage_newell[g + 1]) << kLanes;
  }
  const I valid = lane_index < lanes_below;
  if (!kPair && grp.stencil < 0 && !mixed && L.patches[grp.patch].regular < 0) {
    for (int l = 0; l < grp.count; ++l) deferred[n_deferred++] = static_cast<int32_t>(slot) + l;
    return;
  }
  MixedLanes lanes;
  I irregular{};
  if constexpr (!kPair) {
    if (mixed) {
      lanes = mixed_lanes(L, pose, slot);
      irregular = lanes.irregular;
    }
  }
  const F t = !kAny            ? splat<F>(kLimit ? 0.0f : 1.0f)
              : in.translation ? t_in
                               : splat<F>(in.uniform_translation);
  const F r = !kAny         ? splat<F>(kPoly ? 1.0f : 0.0f)
              : in.rotation ? r_in
                            : splat<F>(in.uniform_rotation);
  const I r_limit = r == 0.0f, r_cage = r == 1.0f;
  const I t_limit = t == 0.0f, t_cage = t == 1.0f;
  // Deferred: fractional rotation weights (quaternion blend), lanes on Gregory patches, and
  // lanes that need a limit or cage rotation whose rest rule is a fallback.
  const I lane_bit = (I{} + 1) << lane_index;
  const I nondirect = (lane_bit & static_cast<int32_t>(nondirect_bits)) != 0;
  const I newell = (lane_bit & static_cast<int32_t>(newell_bits)) != 0;
  I defer = valid & (~(r_limit | r_cage) | irregular | (nondirect & r_limit) | (newell & r_cage));
  const F u = load<F>(L.u + slot), v = load<F>(L.v + slot);

  V3T<F> xl{}, xc{}, Cu{}, Cv{};
  RotT<F> Rl{}, Rc{};
  const bool need_limit = !kPoly && (!kAny || bits(valid & ~defer & (r_limit | ~t_cage)) != 0);
  const bool need_cage_rotation = kPoly || (kAny && bits(valid & ~defer & r_cage) != 0);
  // LIMIT lanes (t = r = 0) read nothing of the cage.
  const bool need_cage =
      !kLimit && (!kAny || need_cage_rotation || bits(valid & ~defer & ~t_limit) != 0);
  if (need_limit) {
    V3T<F> Du, Dv;
    if constexpr (kPair)
      pair_limit(L, pose, g, u, v, xl, Du, Dv);
    else
      group_limit(L, pose, grp, lanes, u, v, xl, Du, Dv);
    const I ok = rotation_from_derivatives(Du, Dv, Rl);
    defer |= valid & (kAny ? r_limit : ~I{}) & ~ok;
  }
  if (need_cage) {
    if constexpr (kPair)
      pair_cage(L, pose, g, u, v, xc, Cu, Cv);
    else
      group_cage(L, pose, grp, lanes, slot, u, v, xc, Cu, Cv);
  }
  if (need_cage_rotation) {
    const I ok = rotation_from_derivatives(Cu, Cv, Rc);
    defer |= valid & (kAny ? r_cage : ~I{}) & ~ok;
  }
  const uint32_t defer_bits = bits(defer);
  if ((bits(valid) & ~defer_bits) != 0) {
    V3T<F> moved, x_now;
    if constexpr (!kAny) {
      // One pure type: its rotation, its translation and its precomputed offsets, no masks.
      const RotT<F>& R = kPoly ? Rc : Rl;
      x_now = kLimit ? xl : xc;
      V3T<F> off;
      if (in.offsets_from_bind) {
        off = load3<F>(L.bind_offsets, L.stride, kPoly ? kOffCC : kLimit ? kOffLL : kOffLC, slot);
      } else {
        off = rest_offsets(L, in, slot, vertex,
                           lane_types(t, r_limit, r_cage, t_limit, t_cage, valid));
      }
      moved = apply(R, off);
    } else {
      const RotT<F> R =
          need_cage_rotation
              ? (need_limit ? RotT<F>{select3(r_limit, Rl.t, Rc.t), select3(r_limit, Rl.b, Rc.b),
                                      select3(r_limit, Rl.n, Rc.n)}
                            : Rc)
              : Rl;
      // Rest frame of the lane's type; planes of the other type are only read when a group
      // mixes.
      const LaneTypes<F> ty = lane_types(t, r_limit, r_cage, t_limit, t_cage, valid);
      x_now = ty.lerp(xl, xc);
      const V3T<F> off = rest_offsets(L, in, slot, vertex, ty);
      moved = apply(R, off);
    }
    write_lanes(in, vertex, bits(valid) & ~defer_bits, valid,
                V3T<F>{moved.x + x_now.x, moved.y + x_now.y, moved.z + x_now.z});
  }
  for (int l = 0; l < W; ++l)
    if (defer_bits >> l & 1u) deferred[n_deferred++] = static_cast<int32_t>(slot) + l;
}

#if defined(PTF_KERNEL_PAIRS)
/// The pair g, g + 1 of one pure frame type, out of line: the uniform and the weight-array loops
/// both call this one body (inlined into each, the compiler fused its multiply-adds differently
/// there, and equal weights gave results one rounding apart).
template <Uniform kType>
__attribute__((noinline)) void deform_pair(const Layout& L, const Pose& pose, const Inputs& in,
                                           size_t g, int32_t* deferred, size_t& n_deferred) {
  using F2 = Lanes<2 * kLanes>::F;  // the weights are the type's own: not read
  deform_group<kType, 2 * kLanes>(L, pose, in, g, F2{}, F2{}, deferred, n_deferred);
}

/// Whether groups g and g + 1 run as one pair: both on one regular patch, whose control points
/// the 2 kLanes lanes then share, or each on a regular patch of its own (two patches' odd groups
/// out, which the layout places side by side). Only an even g starts a pair, and callers start at
/// even groups, so the pairs (and the results) do not depend on how the groups are split between
/// calls.
PTF_INLINE bool pairs_with_next(const Layout& L, size_t g, size_t g1) {
  if (g % 2 != 0 || g + 1 >= g1) return false;
  const Group& a = L.groups[g];
  const Group& b = L.groups[g + 1];
  return a.stencil < 0 && b.stencil < 0 && a.patch >= 0 && b.patch >= 0 &&
         L.patches[a.patch].regular >= 0 && L.patches[b.patch].regular >= 0;
}
#endif

/// Calls fn(TypeTag<k>{}): a frame type known at run time as one the templates can take.
template <class Fn>
PTF_INLINE void with_type(Uniform k, Fn&& fn) {
  switch (k) {
    case Uniform::kPoly:
      return fn(TypeTag<Uniform::kPoly>{});
    case Uniform::kLimit:
      return fn(TypeTag<Uniform::kLimit>{});
    case Uniform::kPolyTranslation:
      return fn(TypeTag<Uniform::kPolyTranslation>{});
    case Uniform::kNone:
      return fn(TypeTag<Uniform::kNone>{});
  }
}

size_t deform(const Layout& L, const Pose& pose, const Inputs& in, size_t g0, size_t g1,
              int32_t* deferred) {
  size_t n = 0;
  if (!in.translation && !in.rotation) {
    const float t = in.uniform_translation, r = in.uniform_rotation;
    const vf tv = splat<vf>(t), rv = splat<vf>(r);
    auto run = [&](auto type) {
      constexpr Uniform k = decltype(type)::value;
      for (size_t g = g0; g < g1; ++g) {
#if defined(PTF_KERNEL_PAIRS)
        if constexpr (k != Uniform::kNone) {
          if (pairs_with_next(L, g, g1)) {
            deform_pair<k>(L, pose, in, g, deferred, n);
            ++g;
            continue;
          }
        }
#endif
        deform_group<k>(L, pose, in, g, tv, rv, deferred, n);
      }
    };
    with_type(pure_type(tv, rv, (1u << kLanes) - 1), run);
    return n;
  }
  const vi lane_index = lane_indices<vi>();
  auto weights_of = [&](auto lanes_type, size_t g, auto& t, auto& r) {
    using F = decltype(lanes_type);
    const int32_t* vertex = L.vertex + static_cast<size_t>(kLanes) * g;
    t = in.translation ? gather<F>(in.translation, vertex) : splat<F>(in.uniform_translation);
    r = in.rotation ? gather<F>(in.rotation, vertex) : splat<F>(in.uniform_rotation);
  };
  for (size_t g = g0; g < g1; ++g) {
#if defined(PTF_KERNEL_PAIRS)
    if (pairs_with_next(L, g, g1)) {
      using F2 = Lanes<2 * kLanes>::F;
      F2 t, r;
      weights_of(F2{}, g, t, r);
      const uint32_t valid =
          bits(lane_index < L.groups[g].count) | bits(lane_index < L.groups[g + 1].count) << kLanes;
      const Uniform k = pure_type(t, r, valid);
      if (k != Uniform::kNone) {
        with_type(k, [&](auto type) {
          if constexpr (decltype(type)::value != Uniform::kNone)
            deform_pair<decltype(type)::value>(L, pose, in, g, deferred, n);
        });
        ++g;
        continue;
      }
    }
#endif
    vf t, r;
    weights_of(vf{}, g, t, r);
    with_type(pure_type(t, r, bits(lane_index < L.groups[g].count)), [&](auto type) {
      deform_group<decltype(type)::value>(L, pose, in, g, t, r, deferred, n);
    });
  }
  return n;
}

/// A group's frames (W = kLanes, F = vf) or a pair's (W = 2 kLanes: out[0] and out[1]) into
/// GroupFrames, with the arithmetic deform_group uses, so that the rest pose gives back its input.
template <class F>
PTF_INLINE void group_frames(const Layout& L, const Pose& pose, size_t g, GroupFrames* out) {
  constexpr int W = width_of<F>;
  constexpr bool kPair = W == 2 * kLanes;
  using I = MaskOf<F>;
  const Group& grp = L.groups[g];
  const bool mixed = !kPair && grp.patch < 0 && grp.stencil < 0;
  const size_t slot = static_cast<size_t>(kLanes) * g;
  const F u = load<F>(L.u + slot), v = load<F>(L.v + slot);
  V3T<F> P, Du, Dv, C, Cu, Cv;
  RotT<F> Rl, Rc;
  I okl, okc;
  if constexpr (kPair) {
    pair_limit(L, pose, g, u, v, P, Du, Dv);
    okl = rotation_from_derivatives(Du, Dv, Rl);
    pair_cage(L, pose, g, u, v, C, Cu, Cv);
  } else {
    MixedLanes lanes;
    if (mixed) lanes = mixed_lanes(L, pose, slot);
    group_limit(L, pose, grp, lanes, u, v, P, Du, Dv);
    okl = rotation_from_derivatives(Du, Dv, Rl);
    if (mixed) okl &= ~lanes.irregular;  // Gregory lanes: the scalar path
    group_cage(L, pose, grp, lanes, slot, u, v, C, Cu, Cv);
  }
  okc = rotation_from_derivatives(Cu, Cv, Rc);
  // Lanes [h kLanes, (h + 1) kLanes) of x into dst (h: which group of a pair).
  const auto put = [](float* dst, const F& x, int h) {
    std::memcpy(dst, reinterpret_cast<const float*>(&x) + static_cast<ptrdiff_t>(h) * kLanes,
                kLanes * sizeof(float));
  };
  for (int h = 0; h < W / kLanes; ++h) {
    GroupFrames& f = out[h];
    const RotT<F>* rots[2] = {&Rl, &Rc};
    float(*dsts[2])[kLanes] = {f.Rl, f.Rc};
    for (int k = 0; k < 2; ++k) {
      const V3T<F>* cols[3] = {&rots[k]->t, &rots[k]->b, &rots[k]->n};
      for (int c = 0; c < 3; ++c) {
        put(dsts[k][0 + c], cols[c]->x, h);
        put(dsts[k][3 + c], cols[c]->y, h);
        put(dsts[k][6 + c], cols[c]->z, h);
      }
    }
    put(f.xl[0], P.x, h);
    put(f.xl[1], P.y, h);
    put(f.xl[2], P.z, h);
    put(f.xc[0], C.x, h);
    put(f.xc[1], C.y, h);
    put(f.xc[2], C.z, h);
    f.limit_ok = bits(okl) >> (h * kLanes) & ((1u << kLanes) - 1);
    f.cage_ok = bits(okc) >> (h * kLanes) & ((1u << kLanes) - 1);
  }
}

void frames(const Layout& L, const Pose& pose, size_t g0, size_t g1, GroupFrames* out) {
  for (size_t g = g0; g < g1; ++g) {
    const Group& grp = L.groups[g];
    const bool mixed = grp.patch < 0 && grp.stencil < 0;
    if (grp.stencil < 0 && !mixed && L.patches[grp.patch].regular < 0) continue;
#if defined(PTF_KERNEL_PAIRS)
    if (pairs_with_next(L, g, g1)) {
      group_frames<Lanes<2 * kLanes>::F>(L, pose, g, out + (g - g0));
      ++g;
      continue;
    }
#endif
    group_frames<vf>(L, pose, g, out + (g - g0));
  }
}

/// The lanes whose derivatives define a plane, by this kernel's rule (deform_kernel.h, PlaneFn).
uint32_t planes(const float Du[3][kLanes], const float Dv[3][kLanes]) {
  const V3 du = {load<vf>(Du[0]), load<vf>(Du[1]), load<vf>(Du[2])};
  const V3 dv = {load<vf>(Dv[0]), load<vf>(Dv[1]), load<vf>(Dv[2])};
  RotT<vf> R;
  return bits(rotation_from_derivatives(du, dv, R));
}

#if defined(__AVX__)
typedef double v4d __attribute__((vector_size(32)));
typedef float v4f __attribute__((vector_size(16)));
/// Four doubles at p.
PTF_INLINE v4d load_v4d(const double* p) {
  v4d v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
#endif

void local_points(const double* cp, const int32_t* points16, size_t s0, size_t s1, float* local_cvs,
                  float* origins) {
  for (size_t s = s0; s < s1; ++s) {
    const int32_t* q = points16 + 16 * s;
    const double* o = cp + 4 * static_cast<size_t>(q[0]);
    for (int c = 0; c < 3; ++c) origins[3 * s + static_cast<size_t>(c)] = static_cast<float>(o[c]);
    float* dst = local_cvs + 64 * s;
#if defined(__AVX__)
    // (x, y, z, 0) - origin as four doubles in one register, rounded to four floats at once (the
    // zero lane stays zero).
    const v4d origin = load_v4d(o);
    for (size_t j = 0; j < 16; ++j) {
      const v4f local =
          __builtin_convertvector(load_v4d(cp + 4 * static_cast<size_t>(q[j])) - origin, v4f);
      std::memcpy(dst + 4 * j, &local, sizeof local);
    }
#else
    for (size_t j = 0; j < 16; ++j) {
      const double* p = cp + 4 * static_cast<size_t>(q[j]);
      for (size_t c = 0; c < 3; ++c) dst[4 * j + c] = static_cast<float>(p[c] - o[c]);
      dst[4 * j + 3] = 0.0f;
    }
#endif
  }
}

void stencil_rows(const double* w, const double* weight, const int32_t* row, int n, double* acc) {
  constexpr size_t kRow = 3 * static_cast<size_t>(kLanes);
  // A local copy: the compiler then knows the row cannot alias the accumulator (and vectorises).
  double wl[kRow];
  std::memcpy(wl, w, sizeof wl);
  for (int e = 0; e < n; ++e) {
    double* a = acc + static_cast<size_t>(row[e]) * kRow;
    const double we = weight[e];
    for (size_t m = 0; m < kRow; ++m) a[m] += wl[m] * we;
  }
}

}  // namespace

const Kernel kernel = {&deform, &frames, &planes, &local_points, &stencil_rows, PTF_KERNEL_ISA};

}  // namespace ptf::kernel::PTF_KERNEL_NS
