// Frames: orthonormal, right-handed, finite and not flipped at the places where limit derivatives
// misbehave: extraordinary vertices, creases, boundary corners, n-gon centres, high valence.
#include "ptframes/frame.h"

#include <gtest/gtest.h>

#include <cmath>

#include "fixtures.h"
#include "ptframes/error.h"
#include "ptframes/limit_surface.h"

namespace ptf {
namespace {

void expect_proper_rotation(const double R[3][3], const std::string& where) {
  for (int a = 0; a < 3; ++a)
    for (int b = 0; b < 3; ++b) {
      double d = 0;
      for (int r = 0; r < 3; ++r) d += R[r][a] * R[r][b];
      EXPECT_NEAR(d, a == b ? 1.0 : 0.0, 1e-12) << where;
    }
  const double det = R[0][0] * (R[1][1] * R[2][2] - R[1][2] * R[2][1]) -
                     R[0][1] * (R[1][0] * R[2][2] - R[1][2] * R[2][0]) +
                     R[0][2] * (R[1][0] * R[2][1] - R[1][1] * R[2][0]);
  EXPECT_NEAR(det, 1.0, 1e-12) << where;
}

/// Checks limit and cage frames at (u,v) on every ptex face of a cage; the normals must agree in
/// orientation with the cage's own (outward) face normal: no flips.
void check_frames(const Cage& cage, const std::vector<std::pair<double, double>>& uvs,
                  const std::string& name) {
  auto s = LimitSurface::create(cage.topology);
  std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
  s->compute_control_points(cage.positions.data(), cp.data());
  for (int p = 0; p < s->ptex_face_count(); ++p)
    for (auto [u, v] : uvs) {
      const std::string where = name + " ptex " + std::to_string(p) + " (" + std::to_string(u) +
                                "," + std::to_string(v) + ")";
      SurfaceSample ls, cs;
      s->evaluate(cp.data(), {p, u, v}, ls);
      s->evaluate_cage(cage.positions.data(), {p, u, v}, cs);
      double q[4][3];
      s->cage_quad_corners(cage.positions.data(), p, q);
      const double I[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
      Frame cf;
      ASSERT_TRUE(cage_frame(cs, q, I, cf)) << where;
      Frame poison;  // a fallback that would fail the checks below: it must not be needed
      for (auto& row : poison.R) row[0] = row[1] = row[2] = 0;
      const Frame lf = limit_frame_at(*s, cp.data(), {p, u, v}, poison);
      // Continuity: the frame here agrees with one evaluated a little way inside the face.
      const Frame inside =
          limit_frame_at(*s, cp.data(), {p, u + (0.5 - u) * 0.02, v + (0.5 - v) * 0.02}, poison);
      const double agree =
          lf.R[0][2] * inside.R[0][2] + lf.R[1][2] * inside.R[1][2] + lf.R[2][2] * inside.R[2][2];
      EXPECT_GT(agree, 0.95) << where;
      expect_proper_rotation(lf.R, where + " limit");
      expect_proper_rotation(cf.R, where + " cage");
      // The limit normal and the cage sub-quad normal point to the same side.
      const double dot =
          lf.R[0][2] * cf.R[0][2] + lf.R[1][2] * cf.R[1][2] + lf.R[2][2] * cf.R[2][2];
      EXPECT_GT(dot, 0.0) << where;
    }
}

const std::vector<std::pair<double, double>> kCornersAndEdges = {
    {0, 0}, {1, 0}, {1, 1}, {0, 1}, {0.5, 0}, {0, 0.5}, {0.5, 0.5}, {1e-7, 1e-7}};

TEST(Frames, AtExtraordinaryVerticesOfACube) {
  check_frames(test::cube(), kCornersAndEdges, "cube");
}
TEST(Frames, OnCreasesAndSemiSharpEdges) {
  check_frames(test::creased_cube(), kCornersAndEdges, "creased cube");
}
TEST(Frames, AtBoundaryCornersAndEdges) {
  check_frames(test::grid(3, 2), kCornersAndEdges, "grid");
}
TEST(Frames, AtNgonCentresAndTriangles) {
  check_frames(test::pentagon_pyramid(), kCornersAndEdges, "pentagon pyramid");
}
TEST(Frames, AtAHighValenceVertex) {
  check_frames(test::fan(11), kCornersAndEdges, "fan");
}

TEST(Frames, DegenerateDerivativesFallBack) {
  SurfaceSample s{};
  s.Du[0] = 1;
  s.Dv[0] = 2;  // parallel
  Frame fb;
  const double I[3][3] = {{0, -1, 0}, {1, 0, 0}, {0, 0, 1}};
  std::copy(&I[0][0], &I[0][0] + 9, &fb.R[0][0]);
  const Frame f = limit_frame(s, fb);
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) EXPECT_EQ(f.R[r][c], I[r][c]);
}

TEST(Frames, FrameTypesMapToTheMemosWeights) {
  EXPECT_EQ(frame_type_weights(FrameType::Poly).translation, 1.f);
  EXPECT_EQ(frame_type_weights(FrameType::Poly).rotation, 1.f);
  EXPECT_EQ(frame_type_weights(FrameType::Limit).translation, 0.f);
  EXPECT_EQ(frame_type_weights(FrameType::Limit).rotation, 0.f);
  EXPECT_EQ(frame_type_weights(FrameType::PolyTranslation).translation, 1.f);
  EXPECT_EQ(frame_type_weights(FrameType::PolyTranslation).rotation, 0.f);
  EXPECT_EQ(parse_frame_type("poly-translation"), FrameType::PolyTranslation);
  EXPECT_EQ(parse_frame_type("LIMIT"), FrameType::Limit);
  EXPECT_THROW(parse_frame_type("smooth"), Error);
}

}  // namespace
}  // namespace ptf
