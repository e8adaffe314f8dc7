// Small fixed-size vector helpers shared by the core's sources (not installed).
#pragma once

#include <cmath>

namespace ptf::detail {

template <class T>
inline T dot3(const T a[3], const T b[3]) {
  return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}
template <class T>
inline void cross3(const T a[3], const T b[3], T out[3]) {
  const T x = a[1] * b[2] - a[2] * b[1];
  const T y = a[2] * b[0] - a[0] * b[2];
  const T z = a[0] * b[1] - a[1] * b[0];
  out[0] = x;
  out[1] = y;
  out[2] = z;
}
template <class T>
inline T length3(const T a[3]) {
  return std::sqrt(dot3(a, a));
}
template <class T>
inline void sub3(const T a[3], const T b[3], T out[3]) {
  out[0] = a[0] - b[0];
  out[1] = a[1] - b[1];
  out[2] = a[2] - b[2];
}
template <class T>
inline T distance_squared3(const T a[3], const T b[3]) {
  const T d[3] = {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
  return dot3(d, d);
}

/// Unit quaternion (w, x, y, z) of a rotation matrix R[row][col] (Shepperd's method: picks the
/// largest diagonal term for numerical stability).
template <class T, class Q>
inline void quat_from_matrix(const T R[3][3], Q q[4]) {
  const T tr = R[0][0] + R[1][1] + R[2][2];
  T w, x, y, z;
  if (tr > 0) {
    const T s = std::sqrt(tr + T(1)) * T(2);
    w = T(0.25) * s;
    x = (R[2][1] - R[1][2]) / s;
    y = (R[0][2] - R[2][0]) / s;
    z = (R[1][0] - R[0][1]) / s;
  } else if (R[0][0] > R[1][1] && R[0][0] > R[2][2]) {
    const T s = std::sqrt(T(1) + R[0][0] - R[1][1] - R[2][2]) * T(2);
    w = (R[2][1] - R[1][2]) / s;
    x = T(0.25) * s;
    y = (R[0][1] + R[1][0]) / s;
    z = (R[0][2] + R[2][0]) / s;
  } else if (R[1][1] > R[2][2]) {
    const T s = std::sqrt(T(1) + R[1][1] - R[0][0] - R[2][2]) * T(2);
    w = (R[0][2] - R[2][0]) / s;
    x = (R[0][1] + R[1][0]) / s;
    y = T(0.25) * s;
    z = (R[1][2] + R[2][1]) / s;
  } else {
    const T s = std::sqrt(T(1) + R[2][2] - R[0][0] - R[1][1]) * T(2);
    w = (R[1][0] - R[0][1]) / s;
    x = (R[0][2] + R[2][0]) / s;
    y = (R[1][2] + R[2][1]) / s;
    z = T(0.25) * s;
  }
  const T n = std::sqrt(w * w + x * x + y * y + z * z);
  q[0] = Q(w / n);
  q[1] = Q(x / n);
  q[2] = Q(y / n);
  q[3] = Q(z / n);
}

/// Rotation matrix of a unit quaternion (w, x, y, z).
template <class T>
inline void matrix_from_quat(const T q[4], T R[3][3]) {
  const T w = q[0], x = q[1], y = q[2], z = q[3];
  R[0][0] = 1 - 2 * (y * y + z * z);
  R[0][1] = 2 * (x * y - w * z);
  R[0][2] = 2 * (x * z + w * y);
  R[1][0] = 2 * (x * y + w * z);
  R[1][1] = 1 - 2 * (x * x + z * z);
  R[1][2] = 2 * (y * z - w * x);
  R[2][0] = 2 * (x * z - w * y);
  R[2][1] = 2 * (y * z + w * x);
  R[2][2] = 1 - 2 * (x * x + y * y);
}

/// Rotates v by the inverse of unit quaternion q (w, x, y, z): out = R(q)^T v, via
/// v + 2w (v x u) + 2 u x (u x v) with u = (x, y, z), which is R(q)^T v for unit q.
template <class T>
inline void rotate_by_inverse(const T q[4], const T v[3], T out[3]) {
  const T u[3] = {-q[1], -q[2], -q[3]};  // the conjugate's vector part
  T t[3];
  cross3(u, v, t);
  for (T& x : t) x *= T(2);
  T ut[3];
  cross3(u, t, ut);
  for (int c = 0; c < 3; ++c) out[c] = v[c] + q[0] * t[c] + ut[c];
}

/// Normalized lerp between unit quaternions along the shorter arc; nlerp(a, b, 0) == a and
/// nlerp(a, b, 1) == +-b exactly, so the memo's pure frame types are reproduced bit for bit.
template <class T>
inline void quat_nlerp(const T a[4], const T b[4], T r, T out[4]) {
  if (r <= T(0)) {
    for (int i = 0; i < 4; ++i) out[i] = a[i];
    return;
  }
  if (r >= T(1)) {
    for (int i = 0; i < 4; ++i) out[i] = b[i];
    return;
  }
  const T d = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
  const T sb = d < T(0) ? -r : r;
  T q[4];
  T n2 = 0;
  for (int i = 0; i < 4; ++i) {
    q[i] = (T(1) - r) * a[i] + sb * b[i];
    n2 += q[i] * q[i];
  }
  // Antipodal inputs with r = 1/2 cancel exactly; keep `a` rather than divide by zero.
  if (!(n2 > T(1e-20))) {
    for (int i = 0; i < 4; ++i) out[i] = a[i];
    return;
  }
  const T inv = T(1) / std::sqrt(n2);
  for (int i = 0; i < 4; ++i) out[i] = q[i] * inv;
}

}  // namespace ptf::detail
