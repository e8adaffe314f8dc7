// Closest point on a triangle (Ericson, Real-Time Collision Detection, 5.1.5), used by the bind's
// Embree point-query callback: one triangle in double, and eight at once in float. Not installed.
#pragma once

#include <cstring>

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

/// Eight triangles (a, a + u, a + v) lane by lane, with their edges' dot products, for
/// closest_points_on_triangles.
struct TriangleLanes {
  static constexpr int kLanes = 8;
  float ax[kLanes], ay[kLanes], az[kLanes];  ///< corner a
  float ux[kLanes], uy[kLanes], uz[kLanes];  ///< b - a
  float vx[kLanes], vy[kLanes], vz[kLanes];  ///< c - a
  float uu[kLanes], uv[kLanes], vv[kLanes];  ///< u.u, u.v, v.v
  /// Sets lane l to triangle (a, b, c).
  void set(int l, const float a[3], const float b[3], const float c[3]) {
    ax[l] = a[0], ay[l] = a[1], az[l] = a[2];
    ux[l] = b[0] - a[0], uy[l] = b[1] - a[1], uz[l] = b[2] - a[2];
    vx[l] = c[0] - a[0], vy[l] = c[1] - a[1], vz[l] = c[2] - a[2];
    uu[l] = ux[l] * ux[l] + uy[l] * uy[l] + uz[l] * uz[l];
    uv[l] = ux[l] * vx[l] + uy[l] * vy[l] + uz[l] * vz[l];
    vv[l] = vx[l] * vx[l] + vy[l] * vy[l] + vz[l] * vz[l];
  }
};

/// The closest points of eight triangles to p in float, all lanes at once: Ericson's regions
/// (closest_point_on_triangle's) chosen by masks instead of branches. Per lane, the squared
/// distance and the barycentric weights of the closest point, exactly 0 off its region's corners
/// as there. A lane whose triangle has (nearly) no area gives some point of the triangle or a
/// non-finite distance: the caller sends such triangles to closest_point_on_triangle.
///   p   query point
///   d2  #8 squared distances
///   wa, wb, wc  #8 weights of a, b and c
inline void closest_points_on_triangles(const TriangleLanes& T, const float p[3], float d2[8],
                                        float wa[8], float wb[8], float wc[8]) {
  // Four lanes at a time: SSE registers, which every x86-64 has (eight-wide vectors without AVX
  // spill to the stack).
  typedef float v4sf __attribute__((vector_size(16)));
  for (int h = 0; h < TriangleLanes::kLanes; h += 4) {
    // Loaded by memcpy: the lanes have a float's alignment only (an alignment-reducing vector
    // typedef is not honoured by every compiler: Clang emitted aligned loads from one), and a
    // vector returned by value changes the ABI on some targets (-Wpsabi).
    const auto load = [h](v4sf& r, const float* x) { std::memcpy(&r, x + h, sizeof r); };
    const v4sf zero = {}, one = zero + 1.0f;
    v4sf ux, uy, uz, vx, vy, vz, ax, ay, az, uu, uv, vv;
    load(ux, T.ux), load(uy, T.uy), load(uz, T.uz);
    load(vx, T.vx), load(vy, T.vy), load(vz, T.vz);
    load(ax, T.ax), load(ay, T.ay), load(az, T.az);
    load(uu, T.uu), load(uv, T.uv), load(vv, T.vv);
    const v4sf px = p[0] - ax, py = p[1] - ay, pz = p[2] - az;  // p - a
    const v4sf d1 = ux * px + uy * py + uz * pz;                // u.(p - a)
    const v4sf d2_ = vx * px + vy * py + vz * pz;               // v.(p - a)
    const v4sf d3 = d1 - uu, d4 = d2_ - uv;                     // u.(p - b), v.(p - b)
    const v4sf d5 = d1 - uv, d6 = d2_ - vv;                     // u.(p - c), v.(p - c)
    const v4sf va = d3 * d6 - d5 * d4, vb = d5 * d2_ - d1 * d6, vc = d1 * d4 - d3 * d2_;
    // Inside, then the regions in reverse order of Ericson's tests, so that the first test that
    // holds there decides here too.
    const v4sf inv = one / (va + vb + vc);
    v4sf s = vb * inv, t = vc * inv, r = one - s - t;  // weights of b, c, a
    // Where mask m holds, the closest point has weights (wa, wb, wc).
    const auto region = [&](const auto& m, const v4sf& wa_, const v4sf& wb_, const v4sf& wc_) {
      r = m ? wa_ : r;
      s = m ? wb_ : s;
      t = m ? wc_ : t;
    };
    const v4sf e43 = d4 - d3, e56 = d5 - d6;
    const v4sf on_bc = e43 / (e43 + e56), on_ac = d2_ / (d2_ - d6), on_ab = d1 / (d1 - d3);
    region((va <= zero) & (e43 >= zero) & (e56 >= zero), zero, one - on_bc, on_bc);  // edge bc
    region((vb <= zero) & (d2_ >= zero) & (d6 <= zero), one - on_ac, zero, on_ac);   // edge ac
    region((d6 >= zero) & (d5 <= d6), zero, zero, one);                              // corner c
    region((vc <= zero) & (d1 >= zero) & (d3 <= zero), one - on_ab, on_ab, zero);    // edge ab
    region((d3 >= zero) & (d4 <= d3), zero, one, zero);                              // corner b
    region((d1 <= zero) & (d2_ <= zero), one, zero, zero);                           // corner a
    const v4sf qx = s * ux + t * vx - px, qy = s * uy + t * vy - py, qz = s * uz + t * vz - pz;
    const v4sf dist2 = qx * qx + qy * qy + qz * qz;
    std::memcpy(d2 + h, &dist2, sizeof dist2);
    std::memcpy(wa + h, &r, sizeof r);
    std::memcpy(wb + h, &s, sizeof s);
    std::memcpy(wc + h, &t, sizeof t);
  }
}

}  // namespace ptf::detail
