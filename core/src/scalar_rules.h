// The numerical rules every scalar evaluation path shares: the limit surface and the frames in
// double (bind time, references), the deformer's per-vertex path in float. One definition each,
// templated on the precision. The SIMD kernel (deform_kernel.inc) repeats them lane by lane for
// its two ISA builds with the same thresholds (degenerate_thresholds.h);
// tests/core/scalar_rules_test.cpp ties the two together at those thresholds.
#pragma once

#include <cmath>
#include <cstddef>
#include <type_traits>
#if defined(__SSE__)
#include <xmmintrin.h>
#endif

#include "degenerate_thresholds.h"
#include "ptframes/span.h"
#include "vec.h"

namespace ptf::rules {

/// Uniform cubic B-spline basis B and its first derivative D at s in [0,1] (optionally the second,
/// DD), with a boundary's phantom point folded in: OpenSubdiv's rule for regular boundary patches,
/// P_-1 = 2 P_0 - P_1, where `lo` / `hi` say which end is a boundary. (The SIMD kernel evaluates
/// the same polynomials in power form by Horner: equal up to rounding.)
template <class T>
inline void bspline_basis(T s, bool lo, bool hi, T B[4], T D[4], T* DD = nullptr) {
  const T s2 = s * s, s3 = s2 * s, t = 1 - s;
  B[0] = t * t * t / 6;
  B[1] = (3 * s3 - 6 * s2 + 4) / 6;
  B[2] = (-3 * s3 + 3 * s2 + 3 * s + 1) / 6;
  B[3] = s3 / 6;
  D[0] = -t * t / 2;
  D[1] = (3 * s2 - 4 * s) / 2;
  D[2] = (-3 * s2 + 2 * s + 1) / 2;
  D[3] = s2 / 2;
  if (DD) DD[0] = t, DD[1] = 3 * s - 2, DD[2] = 1 - 3 * s, DD[3] = s;
  for (T* w : {B, D, DD}) {
    if (!w) continue;
    if (lo) w[1] += 2 * w[0], w[2] -= w[0], w[0] = 0;
    if (hi) w[2] += 2 * w[3], w[1] -= w[3], w[3] = 0;
  }
}

/// The cage's bilinear surface on a ptex sub-quad at (u, v): point C and derivatives Cu, Cv
/// (either may be null). Corners q0..q3 in the sub-quad's order: (0,0), (1,0), (1,1), (0,1).
template <class T>
inline void bilinear(const T q0[3], const T q1[3], const T q2[3], const T q3[3], T u, T v, T C[3],
                     T Cu[3] = nullptr, T Cv[3] = nullptr) {
  for (int c = 0; c < 3; ++c) {
    C[c] = (1 - u) * (1 - v) * q0[c] + u * (1 - v) * q1[c] + u * v * q2[c] + (1 - u) * v * q3[c];
    if (Cu) Cu[c] = (1 - v) * (q1[c] - q0[c]) + v * (q2[c] - q3[c]);
    if (Cv) Cv[c] = (1 - u) * (q3[c] - q0[c]) + u * (q2[c] - q1[c]);
  }
}

/// rules::bilinear for a sub-quad stored as its (0,0) corner q0 and the other corners' offsets from
/// it, d1 = q1 - q0, d2 = q2 - q0, d3 = q3 - q0 (the deformer's pose layout). The offsets of a
/// small face far from the origin keep their relative precision in float, where absolute corners
/// would carry the rounding of their magnitude into the derivatives (and so into the frame).
template <class T>
inline void bilinear_from_offsets(const T q0[3], const T d1[3], const T d2[3], const T d3[3], T u,
                                  T v, T C[3], T Cu[3] = nullptr, T Cv[3] = nullptr) {
  for (int c = 0; c < 3; ++c) {
    C[c] = q0[c] + (u * (1 - v) * d1[c] + u * v * d2[c] + (1 - u) * v * d3[c]);
    if (Cu) Cu[c] = (1 - v) * d1[c] + v * (d2[c] - d3[c]);
    if (Cv) Cv[c] = (1 - u) * d3[c] + u * (d2[c] - d1[c]);
  }
}

/// Whether derivatives of squared lengths lu2, lv2 whose cross product has squared length ln2
/// define a plane: neither vanishes and sin^2 of their angle exceeds min_sin2.
template <class T>
constexpr bool derivatives_define_plane(T lu2, T lv2, T ln2, T min_sin2) {
  return lu2 > T(kMinLength2) && lv2 > T(kMinLength2) && ln2 > min_sin2 * lu2 * lv2;
}

/// The frame rotation of surface derivatives: columns tangent, bitangent, normal, with normal
/// N = normalize(Du x Dv), tangent normalize(Du) (orthogonal to N already), bitangent N x T.
/// Returns false, leaving R untouched, when Du, Dv define no plane at min_sin2 (the caller falls
/// back: frame.h, deformer_state.h's LimitRule). NaN input returns false.
template <class T>
inline bool rotation_from_derivatives(const T Du[3], const T Dv[3], T R[3][3],
                                      T min_sin2 = T(kMinSin2)) {
  T N[3];
  detail::cross3(Du, Dv, N);
  const T lu2 = detail::dot3(Du, Du), lv2 = detail::dot3(Dv, Dv), ln2 = detail::dot3(N, N);
  if (!derivatives_define_plane(lu2, lv2, ln2, min_sin2)) return false;
  T inv_n, inv_t;
#if defined(__SSE__)
  if constexpr (std::is_same_v<T, float>) {
    // Both reciprocal square roots in one sqrtps + divps: IEEE-exact like the scalar code (so
    // results match on every CPU), half the latency of the deformer's per-vertex path.
    alignas(16) float inv[4];
    _mm_store_ps(inv,
                 _mm_div_ps(_mm_set1_ps(1.0f), _mm_sqrt_ps(_mm_setr_ps(ln2, lu2, 1.0f, 1.0f))));
    inv_n = inv[0], inv_t = inv[1];
  } else
#endif
  {
    inv_n = T(1) / std::sqrt(ln2), inv_t = T(1) / std::sqrt(lu2);
  }
  const T n[3] = {N[0] * inv_n, N[1] * inv_n, N[2] * inv_n};
  const T t[3] = {Du[0] * inv_t, Du[1] * inv_t, Du[2] * inv_t};
  T B[3];
  detail::cross3(n, t, B);
  for (int r = 0; r < 3; ++r) {
    R[r][0] = t[r];
    R[r][1] = B[r];
    R[r][2] = n[r];
  }
  return true;
}

/// Whether w is a weight in [0, 1] (false for NaN).
constexpr bool is_unit_weight(float w) {
  return w >= 0.0f && w <= 1.0f;
}

/// Checks per-vertex weights: empty (no array) or n values, each in [0, 1].
///   w     the weights, or empty
///   n     skin vertices
///   what  what they are, singular ("translation weight"), for the message
/// Throws Error(SizeMismatch) for a wrong count, Error(OutOfRange) naming the first bad vertex.
void check_unit_weights(Span<const float> w, size_t n, const char* what);

}  // namespace ptf::rules
