// Closest point on a triangle (Ericson, Real-Time Collision Detection, 5.1.5), used by the bind's
// Embree point-query callback. Not installed.
#pragma once

#include "vec.h"

namespace ptf::detail {

/// Closest point of triangle (a, b, c) to p, returned as barycentric weights (wa, wb, wc).
inline void closest_point_on_triangle(const double p[3], const double a[3], const double b[3],
                                      const double c[3], double w[3]) {
  double ab[3], ac[3], ap[3];
  sub3(b, a, ab);
  sub3(c, a, ac);
  sub3(p, a, ap);
  const double d1 = dot3(ab, ap), d2 = dot3(ac, ap);
  if (d1 <= 0 && d2 <= 0) { w[0] = 1; w[1] = 0; w[2] = 0; return; }
  double bp[3];
  sub3(p, b, bp);
  const double d3 = dot3(ab, bp), d4 = dot3(ac, bp);
  if (d3 >= 0 && d4 <= d3) { w[0] = 0; w[1] = 1; w[2] = 0; return; }
  const double vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) {
    const double t = d1 / (d1 - d3);
    w[0] = 1 - t; w[1] = t; w[2] = 0;
    return;
  }
  double cp[3];
  sub3(p, c, cp);
  const double d5 = dot3(ab, cp), d6 = dot3(ac, cp);
  if (d6 >= 0 && d5 <= d6) { w[0] = 0; w[1] = 0; w[2] = 1; return; }
  const double vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) {
    const double t = d2 / (d2 - d6);
    w[0] = 1 - t; w[1] = 0; w[2] = t;
    return;
  }
  const double va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) {
    const double t = (d4 - d3) / ((d4 - d3) + (d5 - d6));
    w[0] = 0; w[1] = 1 - t; w[2] = t;
    return;
  }
  const double denom = va + vb + vc;
  if (!(denom > 0)) { w[0] = 1; w[1] = 0; w[2] = 0; return; }  // degenerate triangle
  const double v = vb / denom, t = vc / denom;
  w[0] = 1 - v - t; w[1] = v; w[2] = t;
}

}  // namespace ptf::detail
