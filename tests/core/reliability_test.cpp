// The reliability matrix, core rows (issue 6): degenerate cages, skin vertices on the awkward spots
// of the limit surface, tiny and far-away skins, and resource limits. Every row either binds and
// deforms to finite positions (with the rest pose reproduced within 1e-5 of the diagonal) or throws
// a specific ptf::Error.
#include <gtest/gtest.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmath>
#include <fstream>

#include "fixtures.h"
#include "ptframes/deformer.h"
#include "ptframes/error.h"
#include "ptframes/limit_surface.h"

namespace ptf {
namespace {

/// Binds, checks rest-pose identity (within `tolerance` x the diagonal) and a posed deform for
/// finiteness.
void expect_binds_and_deforms(const Cage& cage, const std::vector<float>& skin,
                              double tolerance = 1e-5) {
  auto t = std::make_shared<BindTable>(test::bind_cage(cage, skin));
  const Deformer d(t, test::surface_of(*t));
  DeformInputs in;
  in.cage_positions = cage.positions;
  std::vector<float> out(skin.size());
  d.deform(in, out);
  const double diag = bounding_box_diagonal(cage.positions.data(), cage.positions.size() / 3);
  EXPECT_LT(test::max_distance(out, skin), tolerance * std::max(diag, 1.0));
  std::vector<float> posed = cage.positions;
  for (size_t i = 0; i < posed.size(); ++i) posed[i] += 0.3f * std::sin(float(i));
  in.cage_positions = posed;
  d.deform(in, out);
  for (float x : out) ASSERT_TRUE(std::isfinite(x));
}

/// Limit point of a cage at a ptex location (a skin vertex exactly on the surface there).
std::vector<float> limit_point(const Cage& cage, int ptex, double u, double v) {
  auto s = LimitSurface::create(cage.topology);
  std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
  s->compute_control_points(cage.positions.data(), cp.data());
  SurfaceSample x;
  s->evaluate(cp.data(), {ptex, u, v}, x);
  return {float(x.P[0]), float(x.P[1]), float(x.P[2])};
}

TEST(ReliabilityMatrix, CageOfOneTriangle) {
  Cage c;
  c.positions = {0, 0, 0, 1, 0, 0, 0, 1, 0};
  c.topology.vertex_count = 3;
  c.topology.face_sizes = {3};
  c.topology.face_vertices = {0, 1, 2};
  expect_binds_and_deforms(c, {0.2f, 0.2f, 0.3f, 2.f, 2.f, -1.f});
}

TEST(ReliabilityMatrix, ZeroLengthEdge) {
  // Two distinct vertices at one position: the face still has area, so it binds.
  Cage c = test::grid(2, 1);
  // Vertices 1 and 2 both at (1, 0, 0): face 1 (1, 2, 5, 4) keeps the area of a triangle.
  for (int k = 0; k < 3; ++k) c.positions[3 * 2 + k] = c.positions[3 * 1 + k];
  try {
    expect_binds_and_deforms(c, {0.5f, 0.5f, 0.2f, 1.0f, 0.2f, 0.1f});
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::DegenerateGeometry) << e.what();
  }
}

TEST(ReliabilityMatrix, SkinOnAnInfinitelySharpCrease) {
  const Cage c = test::creased_cube();
  // Top face (ptex 1) edge v = 0 runs along the sharp edge 4-5.
  expect_binds_and_deforms(c, limit_point(c, 1, 0.5, 0.0));
}

TEST(ReliabilityMatrix, SkinAtAnExtraordinaryVertex) {
  const Cage c = test::cube();
  expect_binds_and_deforms(c, limit_point(c, 0, 0.0, 0.0));
  const Cage f = test::fan(9);
  expect_binds_and_deforms(f, limit_point(f, 0, 0.0, 0.0));  // valence-9 centre
}

TEST(ReliabilityMatrix, SkinAtABoundaryCorner) {
  const Cage c = test::grid(3, 2);
  expect_binds_and_deforms(c, limit_point(c, 0, 0.0, 0.0));
  expect_binds_and_deforms(c, {-1.f, -1.f, 0.f});  // beyond the corner, in the plane
}

TEST(ReliabilityMatrix, SkinFarAway) {
  const Cage c = test::cube();
  // 1e6 x the cage size. Float offsets of that length carry ~1e-7 relative rounding, so the rest
  // pose is reproduced within 1e-6 of the distance (here ~4e6, i.e. 1.2e6 diagonals).
  expect_binds_and_deforms(c, {2e6f, -1e6f, 3e6f}, 1.2);
}

TEST(ReliabilityMatrix, SkinOfOneAndOfZeroVertices) {
  expect_binds_and_deforms(test::torus(8, 6), {2.7f, 0.f, 0.f});
  try {
    test::bind_cage(test::cube(), std::vector<float>{});
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::EmptyMesh);
  }
}

// A bind over its memory budget is refused before it allocates, naming the sizes.
TEST(ReliabilityMatrix, MemoryBudgetIsEnforced) {
  BindOptions o;
  o.tessellation_rate = 64;
  o.memory_limit_bytes = 256u << 20;
  try {
    test::bind_cage(test::torus(64, 64), std::vector<float>{2.7f, 0.f, 0.f}, {}, o);
    FAIL() << "no error";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::ResourceLimit);
    EXPECT_NE(std::string(e.what()).find("over the limit of 268 MB"), std::string::npos)
        << e.what();
  }
  o.tessellation_rate = 4;  // the same cage within budget binds
  EXPECT_NO_THROW(test::bind_cage(test::torus(64, 64), std::vector<float>{2.7f, 0.f, 0.f}, {}, o));
}

#if !defined(__SANITIZE_ADDRESS__)
// An allocation the machine cannot satisfy is a ptf::Error(ResourceLimit), not an abort. A child
// process caps its address space at its current size + 256 MB and asks for a tessellation that
// needs about 600 MB. (Not in the ASan build: ASan's operator new aborts on out-of-memory by design
// instead of throwing std::bad_alloc; MemoryBudgetIsEnforced covers that build.)
TEST(ReliabilityMatrix, ImpossibleAllocationIsAnError) {
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    size_t pages = 0;
    std::ifstream("/proc/self/statm") >> pages;
    const rlim_t now = rlim_t(pages) * rlim_t(sysconf(_SC_PAGESIZE));
    const rlimit cap = {now + (rlim_t(256) << 20), now + (rlim_t(256) << 20)};
    if (setrlimit(RLIMIT_AS, &cap) != 0) _exit(3);
    BindOptions o;
    o.tessellation_rate = 64;
    try {
      test::bind_cage(test::torus(64, 64), std::vector<float>{2.7f, 0.f, 0.f}, {}, o);
      _exit(2);  // it fit after all: the test did not exercise the limit
    } catch (const Error& e) {
      _exit(e.code() == ErrorCode::ResourceLimit ? 0 : 1);
    } catch (...) {
      _exit(1);
    }
  }
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status)) << "the child died of a signal: an abort, not an error";
  EXPECT_EQ(WEXITSTATUS(status), 0) << "1: wrong error, 2: no error, 3: setrlimit failed";
}
#endif

/// A /proc/self/status field in kB ("VmRSS", "VmHWM"), -1 if missing.
long status_kb(const std::string& field) {
  std::ifstream is("/proc/self/status");
  std::string line;
  while (std::getline(is, line))
    if (line.compare(0, field.size() + 1, field + ":") == 0)
      return std::stol(line.substr(field.size() + 1));
  return -1;
}

// Binding 1M skin vertices on a 1024-face cage needs under 128 MB of memory on top of its input
// (measured in a forked child as peak minus starting resident set; a Release build needs 30-40 MB).
// The ASan build is allowed 1 GB: its shadow memory, redzones and quarantine multiply the
// footprint.
TEST(ReliabilityMatrix, MillionVertexBindStaysWithinMemoryBound) {
#if defined(__SANITIZE_ADDRESS__)
  constexpr long kBoundKb = 1024 * 1024;
#else
  constexpr long kBoundKb = 128 * 1024;
#endif
  const Cage cage = test::torus(32, 32);
  std::vector<float> skin;
  skin.reserve(3 * 1000000);
  for (int k = 0; k < 1000000; ++k) {
    const double a = 2 * M_PI * (k % 1000) / 1000.0, b = 2 * M_PI * (k / 1000) / 1000.0;
    const double R = 2.0, r = 0.66;
    skin.insert(skin.end(), {float((R + r * std::cos(b)) * std::cos(a)),
                             float((R + r * std::cos(b)) * std::sin(a)), float(r * std::sin(b))});
  }
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    const long before = status_kb("VmRSS");
    try {
      const BindTable t = test::bind_cage(cage, skin);
      if (t.skin_vertex_count() != 1000000 || t.unbound_count() != 0) _exit(2);
    } catch (...) {
      _exit(3);
    }
    const long used = status_kb("VmHWM") - before;
    std::fprintf(stderr, "1M-vertex bind: %ld kB over the input\n", used);
    _exit(before > 0 && used < kBoundKb ? 0 : 1);
  }
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), 0) << "1: over the memory bound, 2: not all bound, 3: bind threw";
}

}  // namespace
}  // namespace ptf
