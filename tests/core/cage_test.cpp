// Cage validation: every bad-input class produces its own code and a message naming the culprit.
#include <gtest/gtest.h>

#include "fixtures.h"
#include "ptframes/error.h"

namespace ptf {
namespace {

using test::expect_error;

TEST(Cage, FixturesAreValid) {
  EXPECT_NO_THROW(validate_cage(test::cube()));
  EXPECT_NO_THROW(validate_cage(test::creased_cube()));
  EXPECT_NO_THROW(validate_cage(test::grid(3, 2)));
  EXPECT_NO_THROW(validate_cage(test::torus(8, 6)));
  EXPECT_NO_THROW(validate_cage(test::pentagon_pyramid()));
  EXPECT_NO_THROW(validate_cage(test::fan(7)));
  EXPECT_NO_THROW(validate_cage(test::brow_strip(6, 0.5)));
}

TEST(Cage, EmptyIsRejected) {
  Cage c;
  expect_error([&] { validate_cage(c); }, ErrorCode::EmptyMesh, "affector has no vertices");
  c = test::cube();
  c.topology.face_sizes.clear();
  c.topology.face_vertices.clear();
  expect_error([&] { validate_cage(c); }, ErrorCode::EmptyMesh, "affector has no faces");
}

TEST(Cage, FaceWithTwoVerticesIsRejected) {
  Cage c = test::cube();
  c.topology.face_sizes.push_back(2);
  c.topology.face_vertices.insert(c.topology.face_vertices.end(), {0, 1});
  expect_error([&] { validate_cage(c); }, ErrorCode::InvalidFace, "face 6 has 2 vertices");
}

TEST(Cage, OutOfRangeIndexIsRejected) {
  Cage c = test::cube();
  c.topology.face_vertices[5] = 8;
  expect_error([&] { validate_cage(c); }, ErrorCode::InvalidFace, "uses vertex 8, out of range");
  c.topology.face_vertices[5] = -1;
  expect_error([&] { validate_cage(c); }, ErrorCode::InvalidFace, "uses vertex -1");
}

TEST(Cage, RepeatedIndexIsRejected) {
  Cage c = test::cube();
  c.topology.face_vertices[1] = c.topology.face_vertices[0];
  expect_error([&] { validate_cage(c); }, ErrorCode::InvalidFace, "face 0 uses vertex 0 twice");
}

TEST(Cage, NonFiniteIsRejected) {
  Cage c = test::cube();
  c.positions[7] = std::numeric_limits<float>::quiet_NaN();
  expect_error([&] { validate_cage(c); }, ErrorCode::NonFinite, "affector vertex 2");
  c.positions[7] = std::numeric_limits<float>::infinity();
  expect_error([&] { validate_cage(c); }, ErrorCode::NonFinite, "affector vertex 2");
}

TEST(Cage, ZeroAreaFaceIsRejected) {
  Cage c = test::grid(2, 1);
  // Collapse face 1 (vertices 1,2,5,4) onto a line: move 2 onto 1 and 5 onto 4.
  for (int k = 0; k < 3; ++k) {
    c.positions[3 * 2 + k] = c.positions[3 * 1 + k];
    c.positions[3 * 5 + k] = c.positions[3 * 4 + k];
  }
  expect_error([&] { validate_cage(c); }, ErrorCode::DegenerateGeometry, "face 1 has zero area");
}

TEST(Cage, AllCoincidentIsRejected) {
  Cage c = test::cube();
  std::fill(c.positions.begin(), c.positions.end(), 0.5f);
  expect_error([&] { validate_cage(c); }, ErrorCode::DegenerateGeometry, "all vertices coincide");
}

TEST(Cage, EdgeSharedByThreeFacesIsRejected) {
  Cage c = test::grid(1, 1);  // vertices 0..3
  c.positions.insert(c.positions.end(), {0.5f, -0.5f, 1.f, 0.5f, 0.5f, -1.f});
  c.topology.vertex_count = 6;
  // Two more faces on edge 0-1.
  c.topology.face_sizes.insert(c.topology.face_sizes.end(), {3, 3});
  c.topology.face_vertices.insert(c.topology.face_vertices.end(), {1, 0, 4, 0, 1, 5});
  expect_error([&] { validate_cage(c); }, ErrorCode::NonManifold, "non-manifold");
}

TEST(Cage, InconsistentWindingIsRejected) {
  Cage c = test::grid(2, 1);
  // Flip face 1: its shared edge now runs the same way as in face 0.
  std::reverse(c.topology.face_vertices.begin() + 4, c.topology.face_vertices.end());
  expect_error([&] { validate_cage(c); }, ErrorCode::NonManifold, "affector face 1");
}

TEST(Cage, BowTieVertexIsRejected) {
  // Two triangles touching at vertex 0 only.
  Cage c;
  c.positions = {0, 0, 0, 1, 0, 0, 1, 1, 0, -1, 0, 0.2f, -1, -1, 0};
  c.topology.vertex_count = 5;
  c.topology.face_sizes = {3, 3};
  c.topology.face_vertices = {0, 1, 2, 0, 3, 4};
  expect_error([&] { validate_cage(c); }, ErrorCode::NonManifold, "vertex 0");
}

TEST(Cage, BadCreaseTagsAreRejected) {
  Cage c = test::cube();
  c.topology.edge_sharpness = {{0, 6, 1.f}};
  expect_error([&] { validate_cage(c); }, ErrorCode::InvalidFace, "not an edge of the cage");
  c.topology.edge_sharpness = {{0, 1, -1.f}};
  expect_error([&] { validate_cage(c); }, ErrorCode::OutOfRange, "sharpness");
  c.topology.edge_sharpness = {{0, 1, std::numeric_limits<float>::quiet_NaN()}};
  expect_error([&] { validate_cage(c); }, ErrorCode::OutOfRange, "sharpness");
  c.topology.edge_sharpness.clear();
  c.topology.vertex_sharpness = {{9, 1.f}};
  expect_error([&] { validate_cage(c); }, ErrorCode::InvalidFace, "corner 0 names vertex 9");
}

TEST(Cage, PositionCountMustMatch) {
  Cage c = test::cube();
  c.positions.resize(21);
  expect_error([&] { validate_cage(c); }, ErrorCode::SizeMismatch, "8 vertices but 7 positions");
}

}  // namespace
}  // namespace ptf
