// The ptf tool end to end: exit codes, one "error: ..." line on bad input, no output file left.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "fixtures.h"
#include "ptframes/limit_surface.h"
#include "ptframes/mesh_io.h"

namespace fs = std::filesystem;

namespace ptf {
namespace {

struct CliRun {
  int status;
  std::string out, err;
};

class Cli : public ::testing::Test {
 protected:
  void SetUp() override {
    dir = ::testing::TempDir() + "/ptf_cli_" +
          ::testing::UnitTest::GetInstance()->current_test_info()->name();
    fs::remove_all(dir);
    fs::create_directories(dir);
    Cage c = test::creased_cube();
    PolyMesh cage{c.positions, c.topology.face_sizes, c.topology.face_vertices};
    write_obj(dir + "/cage.obj", cage);
    std::ofstream(dir + "/cage.obj", std::ios::app) << "t crease 2/1/0 4 5 10\n";
    PolyMesh skin = test::skin_grid(-0.8, 0.8, 6, -0.8, 0.8, 6, 1.1);
    write_obj(dir + "/skin.obj", skin);
    for (float& x : cage.positions) x += 0.5f;  // a translated pose
    write_obj(dir + "/posed.obj", cage);
    std::ofstream(dir + "/posed.obj", std::ios::app) << "t crease 2/1/0 4 5 10\n";
  }
  CliRun ptf(const std::string& args) {
    const std::string cmd =
        std::string(PTF_BINARY) + " " + args + " >" + dir + "/out.txt 2>" + dir + "/err.txt";
    const int rc = std::system(cmd.c_str());
    auto slurp = [](const std::string& p) {
      std::ifstream is(p);
      std::stringstream ss;
      ss << is.rdbuf();
      return ss.str();
    };
    return {WIFEXITED(rc) ? WEXITSTATUS(rc) : -1, slurp(dir + "/out.txt"), slurp(dir + "/err.txt")};
  }
  /// A failed run: status 1, exactly one line on stderr starting "error: " and containing `text`.
  void expect_failure(const CliRun& r, const std::string& text) {
    EXPECT_EQ(r.status, 1) << r.err;
    EXPECT_EQ(r.err.rfind("error: ", 0), 0u) << r.err;
    EXPECT_EQ(std::count(r.err.begin(), r.err.end(), '\n'), 1) << r.err;
    EXPECT_NE(r.err.find(text), std::string::npos) << r.err;
  }
  bool exists(const std::string& f) { return fs::exists(dir + "/" + f); }
  size_t files() {
    size_t n = 0;
    for (auto& e : fs::directory_iterator(dir)) n += e.is_regular_file();
    return n;
  }
  std::string dir;
};

// ptf info's distance of the bind-time skin to the limit surface: points placed 0.01 off the
// surface along its normal read back as 0.01 (the closest point of each is where it was placed).
TEST_F(Cli, InfoReportsDistanceToTheLimitSurface) {
  const Cage cage = read_obj_cage(dir + "/cage.obj");
  auto surface = LimitSurface::create(cage.topology);
  std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
  surface->compute_control_points(cage.positions.data(), cp.data());
  PolyMesh points;
  for (int p = 0; p < surface->ptex_face_count(); ++p) {
    SurfaceSample s;
    surface->evaluate(cp.data(), {p, 0.3, 0.6}, s);
    const double n[3] = {s.Du[1] * s.Dv[2] - s.Du[2] * s.Dv[1],
                         s.Du[2] * s.Dv[0] - s.Du[0] * s.Dv[2],
                         s.Du[0] * s.Dv[1] - s.Du[1] * s.Dv[0]};
    const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    for (int k = 0; k < 3; ++k) points.positions.push_back(float(s.P[k] + 0.01 * n[k] / len));
  }
  write_obj(dir + "/points.obj", points);
  ASSERT_EQ(ptf("bind --affector " + dir + "/cage.obj --mesh " + dir + "/points.obj -o " + dir +
                "/p.ptfb")
                .status,
            0);
  const CliRun r = ptf("info " + dir + "/p.ptfb");
  ASSERT_EQ(r.status, 0) << r.err;
  const size_t at = r.out.find("\"distance_to_limit\": {\"max\": ");
  ASSERT_NE(at, std::string::npos) << r.out;
  double max_d = 0, mean_d = 0;
  ASSERT_EQ(std::sscanf(r.out.c_str() + at, "\"distance_to_limit\": {\"max\": %lf, \"mean\": %lf",
                        &max_d, &mean_d),
            2)
      << r.out;
  EXPECT_NEAR(max_d, 0.01, 1e-6);  // float skin positions
  EXPECT_NEAR(mean_d, 0.01, 1e-6);
}

TEST_F(Cli, BindInfoDeformRoundTrip) {
  CliRun r = ptf("bind --affector " + dir + "/cage.obj --mesh " + dir +
                 "/skin.obj --frame-type poly -o " + dir + "/b.ptfb");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_EQ(r.err, "");  // not a terminal: no progress bar
  r = ptf("info " + dir + "/b.ptfb");
  ASSERT_EQ(r.status, 0) << r.err;
  EXPECT_NE(r.out.find("\"skin_vertices\": 49"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("\"poly\": 49"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("\"creases\": 1"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("\"format_version\": 2"), std::string::npos) << r.out;
  r = ptf("deform " + dir + "/b.ptfb --affector " + dir + "/posed.obj -o " + dir + "/out.obj");
  ASSERT_EQ(r.status, 0) << r.err;
  const PolyMesh skin = read_obj(dir + "/skin.obj"), out = read_obj(dir + "/out.obj");
  ASSERT_EQ(out.vertex_count(), skin.vertex_count());
  EXPECT_EQ(out.face_vertices, skin.face_vertices);
  for (size_t i = 0; i < skin.positions.size(); ++i)
    EXPECT_NEAR(out.positions[i], skin.positions[i] + 0.5f, 1e-5);
  // --mesh: explicit input positions, and weight files.
  {
    std::ofstream w(dir + "/t.txt");
    for (int i = 0; i < 49; ++i) w << "1\n";
  }
  r = ptf("deform " + dir + "/b.ptfb --affector " + dir + "/posed.obj --mesh " + dir +
          "/skin.obj --translation-weights " + dir + "/t.txt -o " + dir + "/out2.obj");
  EXPECT_EQ(r.status, 0) << r.err;
}

TEST_F(Cli, UsageErrorsExitTwo) {
  EXPECT_EQ(ptf("").status, 2);
  EXPECT_EQ(ptf("frobnicate").status, 2);
  EXPECT_EQ(ptf("bind --affector " + dir + "/cage.obj").status, 2);
  EXPECT_EQ(ptf("bind --bogus 1").status, 2);
  EXPECT_EQ(ptf("--help").status, 0);
}

TEST_F(Cli, MissingInputLeavesNoOutput) {
  const size_t before = files();
  expect_failure(
      ptf("bind --affector " + dir + "/nope.obj --mesh " + dir + "/skin.obj -o " + dir + "/b.ptfb"),
      "nope.obj");
  EXPECT_FALSE(exists("b.ptfb"));
  EXPECT_EQ(files(), before + 2);  // only out.txt / err.txt of the run
}

TEST_F(Cli, BadWeightsFile) {
  std::ofstream(dir + "/w.txt") << "0.5\n0.5\n";
  expect_failure(ptf("bind --affector " + dir + "/cage.obj --mesh " + dir +
                     "/skin.obj --rotation-weights " + dir + "/w.txt -o " + dir + "/b.ptfb"),
                 "2 weights for 49 skin vertices");
  EXPECT_FALSE(exists("b.ptfb"));
}

TEST_F(Cli, BadFrameType) {
  expect_failure(ptf("bind --affector " + dir + "/cage.obj --mesh " + dir +
                     "/skin.obj --frame-type smooth -o " + dir + "/b.ptfb"),
                 "unknown frame type 'smooth'");
}

TEST_F(Cli, ChangedAffectorIsNamedAndNothingWritten) {
  ASSERT_EQ(
      ptf("bind --affector " + dir + "/cage.obj --mesh " + dir + "/skin.obj -o " + dir + "/b.ptfb")
          .status,
      0);
  std::ofstream(dir + "/posed.obj", std::ios::app) << "v 5 5 5\n";
  expect_failure(
      ptf("deform " + dir + "/b.ptfb --affector " + dir + "/posed.obj -o " + dir + "/out.obj"),
      "affector vertices changed from 8 to 9");
  EXPECT_FALSE(exists("out.obj"));
}

TEST_F(Cli, CorruptBindFile) {
  ASSERT_EQ(
      ptf("bind --affector " + dir + "/cage.obj --mesh " + dir + "/skin.obj -o " + dir + "/b.ptfb")
          .status,
      0);
  fs::resize_file(dir + "/b.ptfb", fs::file_size(dir + "/b.ptfb") - 10);
  expect_failure(ptf("info " + dir + "/b.ptfb"), "truncated");
  expect_failure(
      ptf("deform " + dir + "/b.ptfb --affector " + dir + "/posed.obj -o " + dir + "/out.obj"),
      "truncated");
  EXPECT_FALSE(exists("out.obj"));
}

TEST_F(Cli, OutputIntoMissingFolderFailsCleanly) {
  expect_failure(ptf("bind --affector " + dir + "/cage.obj --mesh " + dir + "/skin.obj -o " + dir +
                     "/no/such/b.ptfb"),
                 "no/such/b.ptfb");
}

}  // namespace
}  // namespace ptf
