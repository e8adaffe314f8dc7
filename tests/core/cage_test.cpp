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

// What OpenSubdiv refines is valid: edges on three faces, bow-tie vertices, inconsistent
// winding, faces repeating a vertex (even with no area), vertices no face uses.
TEST(Cage, NonManifoldTopologyIsValid) {
  for (const Cage& c :
       {test::fin(), test::bow_tie(), test::flipped_grid(), test::repeated_vertex_faces(),
        test::cube_with_loose_vertex(), test::back_to_back()})
    EXPECT_NO_THROW(validate_cage(c));
}

// A face that visits a vertex twice, not one after the other, is pinched there; repeats in a row
// (zero-length edges, also across the face's last and first corner) are not.
TEST(Cage, PinchedVerticesAreTheOnesAFaceVisitsTwiceApart) {
  CageTopology t;
  t.vertex_count = 12;
  t.face_sizes = {6, 4, 6, 4};
  t.face_vertices = {6, 5, 0, 4, 5, 7,  // 5 twice, apart
                     1, 2, 6, 1,        // 1 twice, last and first: in a row
                     6, 0, 2, 2, 2, 4,  // 2 three times: the first and third are apart
                     9, 9, 8, 10};      // in a row
  EXPECT_EQ(pinched_vertices(t), (std::vector<int>{2, 5}));
  EXPECT_TRUE(pinched_vertices(test::grid(3, 3).topology).empty());
}

// Only OpenSubdiv's own limit on valence is refused (Vtr::VALENCE_LIMIT, 65535).
TEST(Cage, FaceBeyondOpenSubdivsValenceLimitIsRejected) {
  CageTopology t;
  t.vertex_count = 70000;
  t.face_sizes = {70000};
  for (int k = 0; k < 70000; ++k) t.face_vertices.push_back(k);
  expect_error([&] { validate_topology(t); }, ErrorCode::InvalidFace,
               "face 0 has 70000 vertices, more than OpenSubdiv's limit of 65535");
  t.vertex_count = 3;
  t.face_sizes.assign(70000, 3);
  t.face_vertices.clear();
  for (int k = 0; k < 70000; ++k) t.face_vertices.insert(t.face_vertices.end(), {0, 1, 2});
  expect_error([&] { validate_topology(t); }, ErrorCode::InvalidFace,
               "affector vertex 0 is used by more than 65535 face corners");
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
