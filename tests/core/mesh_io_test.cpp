// OBJ and weight-file input: vertex order and faces kept exactly, crease tags read, every problem
// reported instead of silently dropped.
#include "ptframes/mesh_io.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <filesystem>
#include <fstream>

#include "fixtures.h"
#include "ptframes/error.h"

namespace ptf {
namespace {

std::string temp_file(const std::string& name, const std::string& text) {
  const std::string dir = ::testing::TempDir() + "/ptf_mesh_io";
  std::filesystem::create_directories(dir);
  const std::string path = dir + "/" + name;
  std::ofstream(path) << text;
  return path;
}

using test::expect_error;

const char* kCubeObj =
    "v -1 -1 -1\nv 1 -1 -1\nv 1 1 -1\nv -1 1 -1\nv -1 -1 1\nv 1 -1 1\nv 1 1 1\nv -1 1 1\n"
    "f 1 4 3 2\nf 5 6 7 8\nf 1 2 6 5\nf 2 3 7 6\nf 3 4 8 7\nf 4 1 5 8\n";

TEST(MeshIo, ReadsVerticesAndFacesInOrder) {
  const PolyMesh m = read_obj(temp_file("cube.obj", kCubeObj));
  const Cage c = test::cube();
  EXPECT_EQ(m.positions, c.positions);
  EXPECT_EQ(m.face_sizes, c.topology.face_sizes);
  EXPECT_EQ(m.face_vertices, c.topology.face_vertices);
}

TEST(MeshIo, ReadsCreaseAndCornerTags) {
  const std::string text = std::string(kCubeObj) + "t crease 2/1/0 4 5 10\nt corner 1/1/0 2 3.5\n";
  const Cage c = read_obj_cage(temp_file("creased.obj", text));
  ASSERT_EQ(c.topology.edge_sharpness.size(), 1u);
  EXPECT_EQ(c.topology.edge_sharpness[0], (EdgeSharpness{4, 5, 10.f}));
  ASSERT_EQ(c.topology.vertex_sharpness.size(), 1u);
  EXPECT_EQ(c.topology.vertex_sharpness[0], (VertexSharpness{2, 3.5f}));
}

// Faces come back exactly as the file lists them, non-manifold and repeating a vertex included
// (OpenSubdiv's catmark_nonman_edges has both; OpenMesh's reader alone would rewrite them).
TEST(MeshIo, NonManifoldFacesSurviveAsListed) {
  const std::string text =
      "v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 -1 0\nv 0 0 1\n"
      "f 1 2 3\nf 2 1 4\nf 1 2 5\nf 1/1 2/2 1/3 3/4\nf -5 -5 -4 -4\n";
  const std::vector<int> sizes = {3, 3, 3, 4, 4};
  const std::vector<int> corners = {0, 1, 2, 1, 0, 3, 0, 1, 4, 0, 1, 0, 2, 0, 0, 1, 1};
  const PolyMesh m = read_obj(temp_file("fin.obj", text));
  EXPECT_EQ(m.face_sizes, sizes);
  EXPECT_EQ(m.face_vertices, corners);
  const Cage c = read_obj_cage(temp_file("fin_cage.obj", text));
  EXPECT_EQ(c.topology.face_sizes, sizes);
  EXPECT_EQ(c.topology.face_vertices, corners);
}

// Every tag of OpenSubdiv's shape files, as its regression suite reads them; rules passed by the
// caller override the file's.
TEST(MeshIo, EveryShapeFileTagIsRead) {
  const std::string text = std::string(kCubeObj) +
                           "t interpolateboundary 1/0/0 0\n"
                           "t creasemethod 0/0/1 chaikin\n"
                           "t smoothtriangles 0/0/1 smooth\n"
                           "t hole 2/0/0 4 1\n"
                           "t facevaryinginterpolateboundary 1/0/0 1\n"
                           "t facevaryingpropagatecorners 1/0/0 1\n"
                           "t vertexedit 4/2/1 1 0 1 0 0.5 1.0 value\n"
                           "t vertexedit 4/2/1 1 0 1 1 0.5 1.0 value\n"
                           "t faceedit 2/0/1 1 0 hole\n";
  const std::string path = temp_file("tags.obj", text);
  ::testing::internal::CaptureStderr();
  const Cage c = read_obj_cage(path);
  const std::string warnings = ::testing::internal::GetCapturedStderr();
  EXPECT_EQ(c.topology.boundary, BoundaryInterpolation::None);
  EXPECT_EQ(c.topology.crease_method, CreaseMethod::Chaikin);
  EXPECT_EQ(c.topology.triangles, TriangleSubdivision::Smooth);
  EXPECT_EQ(c.topology.holes, (std::vector<int>{1, 4}));
  // One line per hierarchical-edit tag name, naming it.
  EXPECT_EQ(std::count(warnings.begin(), warnings.end(), '\n'), 2) << warnings;
  EXPECT_NE(warnings.find("'vertexedit'"), std::string::npos) << warnings;
  EXPECT_NE(warnings.find("'faceedit'"), std::string::npos) << warnings;

  CageRules rules;
  rules.boundary = BoundaryInterpolation::EdgeAndCorner;
  rules.crease_method = CreaseMethod::Normal;
  ::testing::internal::CaptureStderr();
  const Cage o = read_obj_cage(path, rules);
  ::testing::internal::GetCapturedStderr();
  EXPECT_EQ(o.topology.boundary, BoundaryInterpolation::EdgeAndCorner);
  EXPECT_EQ(o.topology.crease_method, CreaseMethod::Normal);
  EXPECT_EQ(o.topology.triangles, TriangleSubdivision::Smooth);  // not overridden
}

TEST(MeshIo, FaceOfFewerThanThreeCornersIsRefused) {
  expect_error([&] { read_obj(temp_file("two.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n")); },
               ErrorCode::Parse, "two.obj:4: face has 2 corner(s), at least 3 needed");
  expect_error([&] { read_obj(temp_file("zero.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 0\n")); },
               ErrorCode::Parse, "zero.obj':4 has a face with a vertex index out of range");
}

TEST(MeshIo, BadInputsAreNamed) {
  expect_error([&] { read_obj(::testing::TempDir() + "/nope.obj"); }, ErrorCode::Io, "cannot open");
  expect_error([&] { read_obj(temp_file("oob.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")); },
               ErrorCode::Parse, "vertex 9");
  expect_error(
      [&] {
        read_obj_cage(temp_file("tag.obj", std::string(kCubeObj) + "t crease 2/1/0 1 7 10\n"));
      },
      ErrorCode::InvalidFace, "not an edge");
  expect_error(
      [&] { read_obj_cage(temp_file("tag2.obj", std::string(kCubeObj) + "t bevel 1/0/0 1\n")); },
      ErrorCode::Parse, "unsupported tag 'bevel'");
  expect_error(
      [&] {
        read_obj_cage(
            temp_file("tag5.obj", std::string(kCubeObj) + "t interpolateboundary 1/0/0 3\n"));
      },
      ErrorCode::Parse, "interpolateboundary 3 is unknown");
  expect_error(
      [&] {
        read_obj_cage(temp_file("tag6.obj", std::string(kCubeObj) + "t creasemethod 0/0/1 soft\n"));
      },
      ErrorCode::Parse, "creasemethod 'soft' is unknown");
  expect_error(
      [&] { read_obj_cage(temp_file("tag7.obj", std::string(kCubeObj) + "t hole 1/0/0 6\n")); },
      ErrorCode::InvalidFace, "hole 0 names face 6");
  expect_error(
      [&] { read_obj_cage(temp_file("tag3.obj", std::string(kCubeObj) + "t crease 2/1/0 1\n")); },
      ErrorCode::Parse, "missing");
  // Found by fuzz_obj_reader: a negative count threw std::length_error past the error handling.
  expect_error(
      [&] {
        read_obj_cage(temp_file("tag4.obj", std::string(kCubeObj) + "t crease -2/1/0 1 2 3\n"));
      },
      ErrorCode::Parse, "invalid counts '-2/1/0'");
}

TEST(MeshIo, FaceCornerWithoutVertexIndexIsRefused) {
  // Found by fuzz_obj_reader: OpenMesh's reader aborts (an assert) on such a corner.
  expect_error(
      [&] {
        read_obj(temp_file("corner.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 /1 3/1\n"));
      },
      ErrorCode::Parse, ":5: face corner '/1' does not start with a vertex index");
  // Found by fuzz_obj_reader again: a vertical tab after the keyword (OpenMesh splits on any
  // space).
  expect_error(
      [&] { read_obj(temp_file("corner_vt.obj", "v 0 0 0\nv 1 0 0\nv 0 1 0\nf\v/0 2/0 /\n")); },
      ErrorCode::Parse, ":4: face corner '/0' does not start with a vertex index");
}

TEST(MeshIo, OpenMeshSeesNoFaceRecord) {
  // Found by fuzz_obj_reader a third time: OpenMesh's face parser asserts (aborts the process) on
  // face records it splits into no vertex. It is given the vertex records only, so any face
  // record, however malformed, gets our own error.
  for (const char* face : {"f\n", "f \t\n", "f\v\n", "f 1/", "f -1 -2 -9\n"}) {
    const std::string text = std::string("v 0 0 0\nv 1 0 0\nv 0 1 0\n") + face;
    EXPECT_THROW(read_obj(temp_file("face.obj", text)), Error) << face;
  }
  // Vertex records between and after faces still count, in order.
  const PolyMesh m = read_obj(temp_file("mixed.obj", "v 0 0 0\nv 1 0 0\nf 1 2 3\nv 0 1 0\n"));
  EXPECT_EQ(m.positions, (std::vector<float>{0, 0, 0, 1, 0, 0, 0, 1, 0}));
  EXPECT_EQ(m.face_vertices, (std::vector<int>{0, 1, 2}));
}

TEST(MeshIo, WritesAndReadsBackExactly) {
  PolyMesh m = test::skin_grid(0, 1, 3, 0, 1, 2, 0.123456789);
  m.positions[4] = 1.0f / 3.0f;
  const std::string path = ::testing::TempDir() + "/ptf_mesh_io/out.obj";
  write_obj(path, m);
  const PolyMesh back = read_obj(path);
  EXPECT_EQ(back.positions, m.positions);
  EXPECT_EQ(back.face_vertices, m.face_vertices);
}

TEST(MeshIo, WeightFiles) {
  EXPECT_EQ(read_weights(temp_file("w.txt", "# t\n0\n0.5\n\n1\n"), 3),
            (std::vector<float>{0, 0.5f, 1}));
  expect_error([&] { read_weights(temp_file("w2.txt", "0\n1.5\n"), 2); }, ErrorCode::OutOfRange,
               ":2: weight 1.5");
  expect_error([&] { read_weights(temp_file("w3.txt", "0\nabc\n"), 2); }, ErrorCode::Parse,
               "not a number");
  expect_error([&] { read_weights(temp_file("w4.txt", "0\n1\n"), 3); }, ErrorCode::SizeMismatch,
               "2 weights for 3");
  expect_error([&] { read_weights(temp_file("w5.txt", "nan\n"), 1); }, ErrorCode::OutOfRange,
               "outside");
}

}  // namespace
}  // namespace ptf
