// The memo's Figure 1 claims, measured on a brow-furrow scene built in code.
//
// Scene: a cage strip of 8 x 2 quads (x in [0,8], y in [0,2]) whose middle row of vertices (y = 1)
// sinks by `depth` (a sine ramp along x, deepest at x = 4): a fold that deepens. The skin is a
// 96 x 48 grid 0.25 above the strip (y in [0.2, 1.8]), bound at rest (flat strip).
//
// Metrics at depth 1 (a 45-degree fold):
//  - crunch: skin faces whose normal turns downward (z < 0), i.e. inverted by the fold;
//  - depth kept: how far the skin above the fold line (x = 4, y = 1) sinks, over the cage's depth.
// Claims (memo sections 3-5) and thresholds:
//  - POLY crunches: >= 1 inverted face;
//  - LIMIT is smooth (0 inverted) but loses depth: kept <= 0.8;
//  - POLY_TRANSLATION has neither: 0 inverted and kept >= 0.95.
#include <gtest/gtest.h>

#include <cmath>

#include "fixtures.h"
#include "ptframes/deformer.h"

namespace ptf {
namespace {

struct FurrowResult {
  int inverted_faces = 0;
  double depth_kept = 0;
};

FurrowResult furrow(FrameType type, double depth) {
  const int nx = 96, ny = 48;
  const PolyMesh skin = test::skin_grid(0.0, 8.0, nx, 0.2, 1.8, ny, 0.25);
  BindOptions o;
  o.default_weights = frame_type_weights(type);
  auto table =
      std::make_shared<BindTable>(test::bind_cage(test::brow_strip(8, 0.0), skin.positions, {}, o));
  const Deformer d(table, test::surface_of(*table));
  const Cage posed = test::brow_strip(8, depth);
  DeformInputs in;
  in.cage_positions = posed.positions;
  std::vector<float> out(skin.positions.size());
  d.deform(in, out);

  FurrowResult r;
  for (size_t f = 0; f < skin.face_sizes.size(); ++f) {
    const int* v = &skin.face_vertices[4 * f];
    auto P = [&](int k) { return &out[3 * v[k]]; };
    // Normal of the quad from its diagonals.
    const double a[3] = {P(2)[0] - P(0)[0], P(2)[1] - P(0)[1], P(2)[2] - P(0)[2]};
    const double b[3] = {P(3)[0] - P(1)[0], P(3)[1] - P(1)[1], P(3)[2] - P(1)[2]};
    const double nz = a[0] * b[1] - a[1] * b[0];
    r.inverted_faces += nz < 0;
  }
  const int centre = (ny / 2) * (nx + 1) + nx / 2;  // x = 4, y = 1
  r.depth_kept = (skin.positions[3 * centre + 2] - out[3 * centre + 2]) / depth;
  return r;
}

TEST(BrowFurrow, PolyCrunchesAtTheFold) {
  const FurrowResult r = furrow(FrameType::Poly, 1.0);
  RecordProperty("inverted_faces", r.inverted_faces);
  EXPECT_GE(r.inverted_faces, 1);
}

TEST(BrowFurrow, LimitIsSmoothButLosesDepth) {
  const FurrowResult r = furrow(FrameType::Limit, 1.0);
  EXPECT_EQ(r.inverted_faces, 0);
  EXPECT_LE(r.depth_kept, 0.8);
}

TEST(BrowFurrow, PolyTranslationKeepsDepthWithoutCrunching) {
  const FurrowResult r = furrow(FrameType::PolyTranslation, 1.0);
  EXPECT_EQ(r.inverted_faces, 0);
  EXPECT_GE(r.depth_kept, 0.95);
}

TEST(BrowFurrow, TheReadmeFigures) {
  // The README's table (fold 45 degrees, skin 0.25 above the cage, grid 96x48): asserted, so the
  // figures cannot drift from what the code does. Inverted faces are counts (exact); depth kept is
  // printed with three decimals (half a unit of the last one).
  struct Figure {
    FrameType type;
    int inverted_faces;
    double depth_kept;
  };
  for (const Figure& f : {Figure{FrameType::Poly, 92, 1.073}, Figure{FrameType::Limit, 0, 0.650},
                          Figure{FrameType::PolyTranslation, 0, 1.000}}) {
    const FurrowResult r = furrow(f.type, 1.0);
    std::printf("  %-17s inverted faces %4d   depth kept %.3f\n", frame_type_name(f.type),
                r.inverted_faces, r.depth_kept);
    EXPECT_EQ(r.inverted_faces, f.inverted_faces) << frame_type_name(f.type);
    EXPECT_NEAR(r.depth_kept, f.depth_kept, 0.0005) << frame_type_name(f.type);
  }
}

}  // namespace
}  // namespace ptf
