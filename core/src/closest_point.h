// Closest point on a triangle (Ericson, Real-Time Collision Detection, 5.1.5), used by the bind's
// Embree point-query callback. Not installed.
#pragma once

#include "vec.h"

namespace ptf::detail {

/// Parameter t in [0, 1] of the closest point a + t (b - a) of segment ab to p (0 if a = b).
inline double closest_on_segment(const double p[3], const double a[3], const double b[3]) {
  double ab[3], ap[3];
  sub3(b, a, ab);
  sub3(p, a, ap);
  const double len2 = dot3(ab, ab);
  if (!(len2 > 0)) return 0.0;
  const double t = dot3(ap, ab) / len2;
  return t < 0 ? 0.0 : t > 1 ? 1.0 : t;
}

/// Closest point of triangle (a, b, c) to p, returned as barycentric weights (wa, wb, wc).
/// A triangle of zero area (coincident or collinear corners, as tessellations of cages with
/// coincident vertices have) is the nearest of its three edges: the region tests below would
/// divide by a zero edge length there.
inline void closest_point_on_triangle(const double p[3], const double a[3], const double b[3],
                                      const double c[3], double w[3]) {
  double ab[3], ac[3], ap[3];
  sub3(b, a, ab);
  sub3(c, a, ac);
  sub3(p, a, ap);
  double n[3];
  cross3(ab, ac, n);
  if (!(dot3(n, n) > 0)) {
    const double* corner[3] = {a, b, c};
    double best = -1;
    for (int e = 0; e < 3; ++e) {
      const double* s0 = corner[e];
      const double* s1 = corner[(e + 1) % 3];
      const double t = closest_on_segment(p, s0, s1);
      double q[3];
      for (int k = 0; k < 3; ++k) q[k] = s0[k] + t * (s1[k] - s0[k]);
      const double d = distance_squared3(p, q);
      if (best < 0 || d < best) {
        best = d;
        w[e] = 1 - t;
        w[(e + 1) % 3] = t;
        w[(e + 2) % 3] = 0;
      }
    }
    return;
  }
  const double d1 = dot3(ab, ap), d2 = dot3(ac, ap);
  if (d1 <= 0 && d2 <= 0) {
    w[0] = 1;
    w[1] = 0;
    w[2] = 0;
    return;
  }
  double bp[3];
  sub3(p, b, bp);
  const double d3 = dot3(ab, bp), d4 = dot3(ac, bp);
  if (d3 >= 0 && d4 <= d3) {
    w[0] = 0;
    w[1] = 1;
    w[2] = 0;
    return;
  }
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double t = d1 / (d1 - d3);
    w[0] = 1 - t;
    w[1] = t;
    w[2] = 0;
    return;
  }
  double cp[3];
  sub3(p, c, cp);
  const double d5 = dot3(ab, cp), d6 = dot3(ac, cp);
  if (d6 >= 0 && d5 <= d6) {
    w[0] = 0;
    w[1] = 0;
    w[2] = 1;
    return;
  }
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double t = d2 / (d2 - d6);
    w[0] = 1 - t;
    w[1] = 0;
    w[2] = t;
    return;
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double t = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    w[0] = 0;
    w[1] = 1 - t;
    w[2] = t;
    return;
  }
  const double denom = va + vb + vc;
  if (!(denom > 0)) {
    w[0] = 1;
    w[1] = 0;
    w[2] = 0;
    return;
  }  // degenerate triangle
  const double v = vb / denom, t = vc / denom;
  w[0] = 1 - v - t;
  w[1] = v;
  w[2] = t;
}

}  // namespace ptf::detail
