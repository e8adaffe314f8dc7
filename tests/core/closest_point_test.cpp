// The bind index's triangle tests (core/src/closest_point.h): the eight-lane float test against
// the double one, in every region of a triangle, with the error bound the index relies on.
#include "closest_point.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <random>

namespace ptf {
namespace {

using detail::closest_point_on_triangle;
using detail::closest_points_on_triangles;
using detail::TriangleLanes;

/// Which of a triangle's seven closest-point regions barycentric weights w name: 0-2 a corner,
/// 3-5 the edge opposite corner 2, 0, 1 (ab, bc, ca), 6 inside.
int region_of(const double w[3]) {
  const double eps = 1e-12;
  const bool z0 = w[0] < eps, z1 = w[1] < eps, z2 = w[2] < eps;
  if (z1 && z2) return 0;
  if (z0 && z2) return 1;
  if (z0 && z1) return 2;
  if (z2) return 3;
  if (z0) return 4;
  if (z1) return 5;
  return 6;
}

TEST(ClosestPoint, EightLanesInFloatAgreeWithTheDoubleTestInEveryRegion) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> coord(-1.0, 1.0), offset(-3.0, 3.0);
  std::array<int, 7> hits{};
  int checked = 0, other_region = 0;
  for (int round = 0; round < 4000; ++round) {
    TriangleLanes T;
    float corners[8][3][3];
    for (int l = 0; l < TriangleLanes::kLanes; ++l) {
      for (auto& corner : corners[l])
        for (float& x : corner) x = float(coord(rng));
      T.set(l, corners[l][0], corners[l][1], corners[l][2]);
    }
    // Points around the triangles, often far outside them (corner and edge regions).
    const float p[3] = {float(offset(rng)), float(offset(rng)), float(offset(rng))};
    float d2[8], wa[8], wb[8], wc[8];
    closest_points_on_triangles(T, p, d2, wa, wb, wc);
    for (int l = 0; l < TriangleLanes::kLanes; ++l) {
      double a[3], b[3], c[3], x[3], w[3];
      for (int k = 0; k < 3; ++k) {
        a[k] = corners[l][0][k], b[k] = corners[l][1][k], c[k] = corners[l][2][k], x[k] = p[k];
      }
      // The index measures triangles whose smallest angle has sin^2 of at least 1e-3 in float.
      double ab[3], ac[3], bc[3], n[3];
      detail::sub3(b, a, ab);
      detail::sub3(c, a, ac);
      detail::sub3(c, b, bc);
      detail::cross3(ab, ac, n);
      const double lab = detail::dot3(ab, ab), lac = detail::dot3(ac, ac),
                   lbc = detail::dot3(bc, bc);
      if (!(detail::dot3(n, n) > 1e-3 * std::max({lab * lac, lab * lbc, lac * lbc}))) continue;
      closest_point_on_triangle(x, a, b, c, w);
      double q[3];
      for (int k = 0; k < 3; ++k) q[k] = w[0] * a[k] + w[1] * b[k] + w[2] * c[k];
      const double exact = std::sqrt(detail::distance_squared3(q, x));
      // The float point is a point of the triangle (weights in [0, 1], summing to at most 1)...
      EXPECT_GE(wb[l], -1e-5f);
      EXPECT_GE(wc[l], -1e-5f);
      EXPECT_NEAR(wa[l] + wb[l] + wc[l], 1.0f, 1e-5f);
      // Off an edge or corner region's corners the weights are exactly 0, as in double (but
      // where rounding puts p in the neighbouring region).
      if ((wa[l] == 0) != (w[0] == 0) || (wb[l] == 0) != (w[1] == 0) || (wc[l] == 0) != (w[2] == 0))
        ++other_region;
      // ...and its distance is the double one to within what the index's slack and lane sagitta
      // allow: 4e-7 of the coordinates' magnitude (here 3) plus 1e-4 of the longest edge.
      const double longest = std::sqrt(std::max({lab, lac, lbc}));
      EXPECT_NEAR(std::sqrt(double(d2[l])), exact, 4e-7 * 3 + 1e-4 * longest)
          << "round " << round << " lane " << l;
      ++hits[size_t(region_of(w))];
      ++checked;
    }
  }
  EXPECT_GT(checked, 20000);
  EXPECT_LT(other_region, checked / 1000);
  for (size_t r = 0; r < hits.size(); ++r) EXPECT_GT(hits[r], 100) << "region " << r;
}

TEST(ClosestPoint, DegenerateLanesGiveNoFalseNearDistance) {
  // A lane of zero area is sent to the double test by the index; whatever the float test gives
  // there, it must not claim a point nearer than the triangle's (or be NaN-free by accident).
  TriangleLanes T;
  const float a[3] = {0, 0, 0}, b[3] = {1, 0, 0}, c[3] = {2, 0, 0};  // collinear
  for (int l = 0; l < TriangleLanes::kLanes; ++l) T.set(l, a, b, c);
  const float p[3] = {0.5f, 1.0f, 0.0f};
  float d2[8], wa[8], wb[8], wc[8];
  closest_points_on_triangles(T, p, d2, wa, wb, wc);
  for (int l = 0; l < TriangleLanes::kLanes; ++l)
    EXPECT_FALSE(std::isfinite(d2[l]) && d2[l] < 1.0f - 1e-6f) << d2[l];
}

}  // namespace
}  // namespace ptf
