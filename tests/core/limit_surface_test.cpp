// The limit surface against an independent OpenSubdiv evaluation path (Bfr, which evaluates base
// faces directly instead of through Far's adaptive patch table), and the cage's ptex convention.
#include "ptframes/limit_surface.h"

#include <gtest/gtest.h>
#include <opensubdiv/far/patchTableFactory.h>
#include <opensubdiv/far/stencilTableFactory.h>
#include <opensubdiv/far/topologyDescriptor.h>
#include <tbb/global_control.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <memory>
#include <thread>

#include "bfr_reference.h"
#include "fixtures.h"
#include "limit_surface_impl.h"
#include "ptframes/deformer.h"
#include "ptframes/error.h"

namespace ptf {
namespace {

namespace Far = OpenSubdiv::Far;
namespace Bfr = OpenSubdiv::Bfr;
namespace Sdc = OpenSubdiv::Sdc;

using test::BfrReference;

/// Max distance between ptframes' limit points and Bfr's over a grid on every ptex face.
double max_deviation_from_bfr(const Cage& cage, int samples, LimitSurfaceOptions options = {}) {
  auto surface = LimitSurface::create(cage.topology, options);
  std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
  surface->compute_control_points(cage.positions.data(), cp.data());
  BfrReference ref(cage, options.smooth_level, options.isolation_level);
  double worst = 0;
  for (int p = 0; p < surface->ptex_face_count(); ++p) {
    const int f = surface->face_of_ptex(p);
    const int sub = p - surface->first_ptex_of_face(f);
    for (int j = 0; j <= samples; ++j)
      for (int i = 0; i <= samples; ++i) {
        const double u = double(i) / samples, v = double(j) / samples;
        SurfaceSample s;
        surface->evaluate(cp.data(), {p, u, v}, s);
        double r[3];
        ref.evaluate(f, sub, u, v, r);
        worst = std::max(
            worst, std::sqrt((s.P[0] - r[0]) * (s.P[0] - r[0]) + (s.P[1] - r[1]) * (s.P[1] - r[1]) +
                             (s.P[2] - r[2]) * (s.P[2] - r[2])));
      }
  }
  return worst / bounding_box_diagonal(cage.positions.data(), cage.positions.size() / 3);
}

// Tolerance: 1e-5 of the bounding-box diagonal (the bar for independent agreement).
constexpr double kAgreement = 1e-5;

TEST(LimitSurface, AgreesWithBfrOnRegularTorus) {
  EXPECT_LT(max_deviation_from_bfr(test::torus(8, 6), 6), kAgreement);
}
TEST(LimitSurface, AgreesWithBfrOnCubeWithExtraordinaryVertices) {
  EXPECT_LT(max_deviation_from_bfr(test::cube(), 8), kAgreement);
}
TEST(LimitSurface, AgreesWithBfrOnCreasedCube) {
  EXPECT_LT(max_deviation_from_bfr(test::creased_cube(), 8), kAgreement);
}
TEST(LimitSurface, AgreesWithBfrOnOpenGridBoundary) {
  EXPECT_LT(max_deviation_from_bfr(test::grid(4, 3), 6), kAgreement);
}
TEST(LimitSurface, AgreesWithBfrOnNgonAndTriangles) {
  EXPECT_LT(max_deviation_from_bfr(test::pentagon_pyramid(), 8), kAgreement);
}
TEST(LimitSurface, AgreesWithBfrOnHighValenceFan) {
  EXPECT_LT(max_deviation_from_bfr(test::fan(9), 8), kAgreement);
}

TEST(LimitSurface, ShallowSmoothIsolationStaysClose) {
  // The documented accuracy of smooth_level 4 (limit_surface.h): within 3e-3 of the diagonal.
  EXPECT_LT(max_deviation_from_bfr(test::fan(9), 8, {8, 4}), 3e-3);
  EXPECT_LT(max_deviation_from_bfr(test::grid(4, 3), 6, {8, 4}), 3e-3);
}

// Smooth interior extraordinary vertices are evaluated exactly (exact_patch.h), so the closed
// cages below are isolated around them only to depth 2. On the level-6 lattice of every ptex
// face's four corner quarters-of-quarters (the exact patches' domains, Gregory end caps at that
// depth) the surface passes through the exact limit points of a uniform refinement (OpenSubdiv's
// limit masks, an independent path): within 1e-12 of the diagonal, where depth-2 Gregory patches
// miss them by up to 1e-3. Valences 2 (a vertex in two quads that share both its edges, as in
// Suzanne), 3 (cube, triangle centres), 5 (pyramid apex, pentagon centre) and 16 (the UV sphere's
// poles; 24 at depth 2 and in the deeper copy at depth 6), and on open boundaries: a vertex in 3
// and in 5 faces, corners of one face.
Cage cube_with_valence_two_vertex() {
  // The cube's top face (4 5 6 7) split by a vertex x at its centre, joined to 4 and 6 only.
  Cage c = test::cube();
  c.positions.insert(c.positions.end(), {0.1f, -0.05f, 1.2f});
  c.topology.vertex_count = 9;
  c.topology.face_sizes = {4, 4, 4, 4, 4, 4, 4};
  c.topology.face_vertices = {0, 3, 2, 1, 4, 5, 6, 8, 4, 8, 6, 7, 0, 1,
                              5, 4, 1, 2, 6, 5, 2, 3, 7, 6, 3, 0, 4, 7};
  return c;
}

/// An open fan of k quads around a boundary vertex (k sectors of a half disk), and a ring of 2k
/// quads around it: the centre is a boundary extraordinary vertex in k faces (the body cage has
/// them with 3), the inner ring's corners interior vertices of valence 3, the outer arc's ends
/// corners of one face.
Cage boundary_fan(int k) {
  std::vector<float> P = {0.f, 0.f, 0.f};
  auto at = [&](double r, double angle, double z) {
    P.insert(P.end(), {float(r * std::cos(angle)), float(r * std::sin(angle)), float(z)});
    return static_cast<int>(P.size() / 3) - 1;
  };
  std::vector<int> e, f, g, h;
  for (int i = 0; i <= k; ++i) e.push_back(at(1.0, M_PI * i / k, 0.1 * std::sin(3.0 * i)));
  for (int i = 0; i < k; ++i) f.push_back(at(1.3, M_PI * (i + 0.5) / k, 0.2));
  for (int i = 0; i <= k; ++i) g.push_back(at(2.0, M_PI * i / k, -0.1 * i));
  for (int i = 0; i < k; ++i) h.push_back(at(2.2, M_PI * (i + 0.5) / k, 0.3));
  Cage c;
  c.positions = P;
  c.topology.vertex_count = static_cast<int>(P.size() / 3);
  auto quad = [&](int a, int b, int cc, int d) {
    c.topology.face_sizes.push_back(4);
    c.topology.face_vertices.insert(c.topology.face_vertices.end(), {a, b, cc, d});
  };
  for (int i = 0; i < k; ++i) {
    const size_t u = static_cast<size_t>(i);
    quad(0, e[u], f[u], e[u + 1]);
    quad(e[u], g[u], h[u], f[u]);
    quad(f[u], h[u], g[u + 1], e[u + 1]);
  }
  return c;
}

TEST(LimitSurface, ExactAtSmoothExtraordinaryVertices) {
  for (const Cage& cage :
       {cube_with_valence_two_vertex(), test::cube(), test::pentagon_pyramid(),
        test::uv_sphere(16, 6), boundary_fan(3), boundary_fan(5), test::uv_sphere(24, 6)}) {
    const auto shallow = LimitSurface::create(cage.topology);
    // Every valence goes to depth 2; above 16 the deeper copy deformers of dense skins read
    // (LimitSurfaceImpl::deeper, depth 6, its patches exact that small) passes the same test.
    std::vector<int> valence(static_cast<size_t>(cage.topology.vertex_count), 0);
    for (const int v : cage.topology.face_vertices) ++valence[static_cast<size_t>(v)];
    const bool high = *std::max_element(valence.begin(), valence.end()) > 16;
    EXPECT_EQ(surface_impl(*shallow).smooth_isolation, 2);
    EXPECT_EQ(surface_impl(*shallow).deeper_isolation, high ? 6 : 0);
    std::vector<std::shared_ptr<const LimitSurface>> surfaces{shallow};
    if (high) {
      ASSERT_TRUE(surface_impl(*shallow).deeper());
      EXPECT_EQ(surface_impl(*shallow).deeper(), surface_impl(*shallow).deeper());  // kept
      EXPECT_EQ(surface_impl(*surface_impl(*shallow).deeper()).smooth_isolation, 6);
      surfaces.push_back(surface_impl(*shallow).deeper());
    }
    for (const auto& surface : surfaces) {
      const LimitSurfaceImpl& impl = surface_impl(*surface);
      EXPECT_FALSE(impl.exact_patches.empty());
      std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
      surface->compute_control_points(cage.positions.data(), cp.data());

      using Point3 = std::array<double, 3>;
      const test::ExactLimitPoints exact(cage, 6);
      std::vector<Point3> limit(exact.all().size() / 3);
      for (size_t i = 0; i < limit.size(); ++i)
        limit[i] = {exact.all()[3 * i], exact.all()[3 * i + 1], exact.all()[3 * i + 2]};
      std::sort(limit.begin(), limit.end(),
                [](const Point3& a, const Point3& b) { return a[0] < b[0]; });
      const double diag = bounding_box_diagonal(cage.positions.data(), cage.positions.size() / 3);
      const double window = 1e-9 * diag;
      auto nearest = [&](const double x[3]) {
        auto it = std::lower_bound(limit.begin(), limit.end(), x[0] - window,
                                   [](const Point3& a, double v) { return a[0] < v; });
        double best = std::numeric_limits<double>::infinity();
        for (; it != limit.end() && (*it)[0] <= x[0] + window; ++it)
          best = std::min(best, std::hypot((*it)[0] - x[0], (*it)[1] - x[1], (*it)[2] - x[2]));
        return best;
      };
      // OpenSubdiv's limit mask at a vertex of valence 2 is not the limit of its own subdivision
      // (Sdc's Catmark scheme gives valence 2 a mask of its own): there the surface is held to
      // continuity instead, its point the limit of the ones approaching it.
      std::vector<int> faces_at(static_cast<size_t>(cage.topology.vertex_count), 0);
      for (const int v : cage.topology.face_vertices) ++faces_at[static_cast<size_t>(v)];
      // Lattice points of level 6 in a ptex face: a quad's spacing 2^-6, an n-gon sub-face's 2^-5.
      double worst = 0, worst_valence_two = 0;
      size_t offset = 0;
      for (int f = 0; f < cage.topology.face_count(); ++f) {
        const int n = cage.topology.face_sizes[static_cast<size_t>(f)];
        for (int sub = 0; sub < (n == 4 ? 1 : n); ++sub) {
          const int p = surface->first_ptex_of_face(f) + sub;
          const int steps = n == 4 ? 64 : 32;
          for (int corner = 0; corner < 4; ++corner) {
            // The cage vertex at this corner of the ptex face, or -1 (an n-gon's midpoints,
            // centre).
            const int vertex = n == 4        ? cage.topology.face_vertices[offset + size_t(corner)]
                               : corner == 0 ? cage.topology.face_vertices[offset + size_t(sub)]
                                             : -1;
            const bool valence_two = vertex >= 0 && faces_at[static_cast<size_t>(vertex)] == 2;
            for (int j = 0; j <= steps / 16; ++j)
              for (int i = 0; i <= steps / 16; ++i) {
                auto at = [&](double a, double b) {
                  SurfaceSample s;
                  surface->evaluate(
                      cp.data(),
                      {p, corner == 1 || corner == 2 ? 1 - a : a, corner >= 2 ? 1 - b : b}, s);
                  return s;
                };
                const SurfaceSample s = at(double(i) / steps, double(j) / steps);
                if (i == 0 && j == 0 && valence_two) {
                  const SurfaceSample near = at(1e-12, 1e-12);
                  worst_valence_two = std::max(
                      worst_valence_two,
                      std::hypot(s.P[0] - near.P[0], s.P[1] - near.P[1], s.P[2] - near.P[2]) /
                          diag);
                  continue;
                }
                worst = std::max(worst, nearest(s.P) / diag);
              }
          }
        }
        offset += static_cast<size_t>(n);
      }
      EXPECT_LT(worst, 1e-12) << cage.topology.face_count() << " faces, depth "
                              << impl.smooth_isolation;
      EXPECT_LT(worst_valence_two, 1e-10) << cage.topology.face_count() << " faces";
    }
  }
}

// Derivatives on the exact patches against central differences of positions, at points 2^-3 to
// 2^-12 from an extraordinary vertex (one to ten ring steps), in all four corners of each ptex
// face: tolerance 1e-5 relative to the derivative's size (central differences with h = 1e-4 of
// the distance to the vertex).
TEST(LimitSurface, ExactPatchDerivativesMatchFiniteDifferences) {
  for (const Cage& cage :
       {cube_with_valence_two_vertex(), test::cube(), test::pentagon_pyramid(),
        test::uv_sphere(16, 6), boundary_fan(3), boundary_fan(1), test::uv_sphere(24, 6)}) {
    const auto surface = LimitSurface::create(cage.topology);
    std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
    surface->compute_control_points(cage.positions.data(), cp.data());
    for (int p = 0; p < surface->ptex_face_count(); ++p)
      for (int corner = 0; corner < 4; ++corner)
        for (const double d : {0.13, 0.011, 3e-4}) {
          const double a = d, b = 0.6 * d;
          const double u = corner == 1 || corner == 2 ? 1 - a : a;
          const double v = corner >= 2 ? 1 - b : b;
          const double h = 1e-4 * d;
          SurfaceSample s, up, um, vp, vm;
          surface->evaluate(cp.data(), {p, u, v}, s, true);
          surface->evaluate(cp.data(), {p, u + h, v}, up, true);
          surface->evaluate(cp.data(), {p, u - h, v}, um, true);
          surface->evaluate(cp.data(), {p, u, v + h}, vp, true);
          surface->evaluate(cp.data(), {p, u, v - h}, vm, true);
          const double size_u = std::hypot(s.Du[0], s.Du[1], s.Du[2]);
          const double size_v = std::hypot(s.Dv[0], s.Dv[1], s.Dv[2]);
          const double size_uu = std::hypot(s.Duu[0], s.Duu[1], s.Duu[2]) + size_u;
          for (int c = 0; c < 3; ++c) {
            EXPECT_NEAR((up.P[c] - um.P[c]) / (2 * h), s.Du[c], 1e-5 * size_u)
                << "ptex " << p << " corner " << corner << " at " << d;
            EXPECT_NEAR((vp.P[c] - vm.P[c]) / (2 * h), s.Dv[c], 1e-5 * size_v)
                << "ptex " << p << " corner " << corner << " at " << d;
            EXPECT_NEAR((up.Du[c] - um.Du[c]) / (2 * h), s.Duu[c], 1e-4 * size_uu / d)
                << "ptex " << p << " corner " << corner << " at " << d;
            EXPECT_NEAR((vp.Du[c] - vm.Du[c]) / (2 * h), s.Duv[c], 1e-4 * size_uu / d)
                << "ptex " << p << " corner " << corner << " at " << d;
          }
        }
  }
}

TEST(LimitSurface, DerivativesMatchFiniteDifferences) {
  // Including n-gon sub-faces, where OpenSubdiv 3.5's own scaling is off by two.
  for (const Cage& cage : {test::cube(), test::pentagon_pyramid(), test::fan(7)}) {
    auto surface = LimitSurface::create(cage.topology);
    std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
    surface->compute_control_points(cage.positions.data(), cp.data());
    const double h = 1e-6;
    for (int p = 0; p < surface->ptex_face_count(); ++p) {
      SurfaceSample s, su, sv;
      surface->evaluate(cp.data(), {p, 0.4, 0.3}, s);
      surface->evaluate(cp.data(), {p, 0.4 + h, 0.3}, su);
      surface->evaluate(cp.data(), {p, 0.4, 0.3 + h}, sv);
      for (int c = 0; c < 3; ++c) {
        EXPECT_NEAR((su.P[c] - s.P[c]) / h, s.Du[c], 1e-4) << "ptex " << p;
        EXPECT_NEAR((sv.P[c] - s.P[c]) / h, s.Dv[c], 1e-4) << "ptex " << p;
      }
    }
  }
}

// Second derivatives (used by the bind's Newton steps) against central differences of the first,
// on regular patches (the tensor-product path, boundary rows folded in on the grid, isolated
// sub-patches on the creased cube) and on Gregory patches. Tolerance 1e-4 absolute + relative.
TEST(LimitSurface, SecondDerivativesMatchFiniteDifferences) {
  for (const Cage& cage :
       {test::torus(8, 6), test::grid(5, 4), test::creased_cube(), test::cube()}) {
    auto surface = LimitSurface::create(cage.topology);
    std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
    surface->compute_control_points(cage.positions.data(), cp.data());
    const double h = 1e-5;
    for (int p = 0; p < surface->ptex_face_count(); ++p)
      for (const auto& [u, v] : {std::pair{0.4, 0.3}, std::pair{0.05, 0.9}, std::pair{0.7, 0.02}}) {
        SurfaceSample s, up, um, vp, vm;
        surface->evaluate(cp.data(), {p, u, v}, s, true);
        surface->evaluate(cp.data(), {p, u + h, v}, up);
        surface->evaluate(cp.data(), {p, u - h, v}, um);
        surface->evaluate(cp.data(), {p, u, v + h}, vp);
        surface->evaluate(cp.data(), {p, u, v - h}, vm);
        for (int c = 0; c < 3; ++c) {
          const double duu = (up.Du[c] - um.Du[c]) / (2 * h), duv = (vp.Du[c] - vm.Du[c]) / (2 * h);
          const double dvv = (vp.Dv[c] - vm.Dv[c]) / (2 * h);
          EXPECT_NEAR(duu, s.Duu[c], 1e-4 * (1 + std::abs(duu)))
              << "ptex " << p << " at " << u << "," << v;
          EXPECT_NEAR(duv, s.Duv[c], 1e-4 * (1 + std::abs(duv)))
              << "ptex " << p << " at " << u << "," << v;
          EXPECT_NEAR(dvv, s.Dvv[c], 1e-4 * (1 + std::abs(dvv)))
              << "ptex " << p << " at " << u << "," << v;
        }
      }
  }
}

TEST(LimitSurface, NgonSubQuadsFollowThePtexConvention) {
  // Sub-quad k of an n-gon: (0,0) at face vertex k, u toward vertex k+1, v toward vertex k-1.
  const Cage cage = test::pentagon_pyramid();
  auto surface = LimitSurface::create(cage.topology);
  const int f = 0;  // the pentagon {4,3,2,1,0}
  const int* fv = cage.topology.face_vertices.data();
  for (int k = 0; k < 5; ++k) {
    const int p = surface->first_ptex_of_face(f) + k;
    double q[4][3];
    surface->cage_quad_corners(cage.positions.data(), p, q);
    const float* a = &cage.positions[3 * fv[k]];
    const float* b = &cage.positions[3 * fv[(k + 1) % 5]];
    for (int c = 0; c < 3; ++c) {
      EXPECT_FLOAT_EQ(float(q[0][c]), a[c]);
      EXPECT_FLOAT_EQ(float(q[1][c]), 0.5f * (a[c] + b[c]));
    }
    // The limit surface agrees: moving along u heads toward the next vertex.
    std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
    surface->compute_control_points(cage.positions.data(), cp.data());
    SurfaceSample s0, s1;
    surface->evaluate(cp.data(), {p, 0.0, 0.0}, s0);
    surface->evaluate(cp.data(), {p, 1.0, 0.0}, s1);
    double to_next = 0, to_prev = 0;
    const float* prev = &cage.positions[3 * fv[(k + 4) % 5]];
    for (int c = 0; c < 3; ++c) {
      to_next += std::pow(s1.P[c] - 0.5 * (a[c] + b[c]), 2);
      to_prev += std::pow(s1.P[c] - 0.5 * (a[c] + prev[c]), 2);
    }
    EXPECT_LT(to_next, to_prev) << "sub-quad " << k;
  }
}

// The closest-point index tessellates ptex faces with regular_grid where one regular patch
// covers the face: its points must be evaluate()'s. Tolerance: 1e-13 of the diagonal (the same
// sums, possibly contracted into different FMAs). Faces with an extraordinary vertex, a boundary
// or a crease are refused there (evaluate serves them), the regular ones are not.
TEST(LimitSurface, RegularGridIsTheLimitSurfaceOnRegularFaces) {
  struct Case {
    Cage cage;
    bool all_regular;  // no extraordinary vertex, crease or boundary
  };
  for (const Case& k : {Case{test::torus(8, 6), true}, Case{test::uv_sphere(12, 6), false},
                        Case{test::creased_cube(), false}, Case{test::grid(5, 4), false},
                        Case{test::pentagon_pyramid(), false}}) {
    const Cage& cage = k.cage;
    const auto surface = LimitSurface::create(cage.topology);
    std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
    surface->compute_control_points(cage.positions.data(), cp.data());
    const double diag = bounding_box_diagonal(cage.positions.data(), cage.positions.size() / 3);
    int regular = 0;
    for (int p = 0; p < surface->ptex_face_count(); ++p) {
      constexpr int n = 5;
      std::vector<double> grid(3 * n * n, -7.0);
      if (!surface_impl(*surface).regular_grid(cp.data(), p, n, grid.data())) {
        EXPECT_TRUE(std::all_of(grid.begin(), grid.end(), [](double x) { return x == -7.0; }));
        continue;
      }
      ++regular;
      for (int j = 0; j < n; ++j)
        for (int i = 0; i < n; ++i) {
          SurfaceSample s;
          surface->evaluate(cp.data(), {p, double(i) / (n - 1), double(j) / (n - 1)}, s);
          for (int c = 0; c < 3; ++c)
            EXPECT_NEAR(grid[3 * (j * n + i) + c], s.P[c], 1e-13 * diag) << "ptex " << p;
        }
    }
    if (k.all_regular)
      EXPECT_EQ(regular, surface->ptex_face_count());
    else
      EXPECT_LT(regular, surface->ptex_face_count());
  }
}

// fuzz_affector's crash (tests/fuzz/corpus/fuzz_affector/pinched_face): a face pinched at vertex
// 5 between two faces that share its edges made OpenSubdiv 3.5's Gregory patches overflow the
// stack. With pinched vertices sharp (cage.h) it has a surface at every depth, and a bind and a
// deform of it stay finite.
TEST(LimitSurface, FacePinchedBetweenItsNeighboursHasASurface) {
  Cage cage;
  cage.topology.vertex_count = 10;
  cage.topology.face_sizes = {4, 6, 5};
  cage.topology.face_vertices = {0, 1, 5, 4, 6, 5, 0, 4, 5, 7, 9, 8, 0, 5, 6};
  cage.positions = {1.0f, -6.5f, -2.6f, 4.4f, -0.25f, 1.0f, 0.0f,  0.0f, 0.25f, 0.0f,
                    0.0f, 0.5f,  0.75f, 0.7f, 0.4f,   1.6f, 0.75f, 0.7f, 0.0f,  0.0f,
                    1.0f, 0.0f,  0.0f,  0.0f, 1.0f,   0.0f, 1.0f,  2.0f, 0.0f,  0.0f};
  ASSERT_EQ(pinched_vertices(cage.topology), std::vector<int>{5});
  for (int level : {2, 4, 8}) {
    LimitSurfaceOptions o;
    o.isolation_level = level;
    o.smooth_level = level;
    const auto surface = LimitSurface::create(cage.topology, o);
    std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
    surface->compute_control_points(cage.positions.data(), cp.data());
    for (int p = 0; p < surface->ptex_face_count(); ++p) {
      if (!surface->has_surface(p)) continue;
      SurfaceSample s;
      surface->evaluate(cp.data(), {p, 0.3, 0.6}, s);
      for (double x : s.P) EXPECT_TRUE(std::isfinite(x)) << "ptex " << p << ", depth " << level;
    }
  }
  const std::vector<float> skin = {0.5f, 0.2f, 0.6f, 1.0f, 0.5f, 0.3f, 0.2f, -1.0f, 0.0f};
  auto table = std::make_shared<BindTable>(test::bind_cage(cage, skin));
  const Deformer d(table, test::surface_of(*table));
  std::vector<float> posed = cage.positions, out(skin.size());
  for (size_t i = 0; i < posed.size(); ++i) posed[i] += 0.1f * float(i % 7);
  DeformInputs in;
  in.cage_positions = posed;
  d.deform(in, out);
  for (float x : out) EXPECT_TRUE(std::isfinite(x));
}

TEST(LimitSurface, PtexNeighboursAreMutual) {
  for (const Cage& cage :
       {test::cube(), test::pentagon_pyramid(), test::fan(6), test::grid(3, 2)}) {
    auto surface = LimitSurface::create(cage.topology);
    for (int p = 0; p < surface->ptex_face_count(); ++p)
      for (int e = 0; e < 4; ++e) {
        const int q = surface->ptex_neighbor(p, e);
        if (q < 0) continue;
        bool back = false;
        for (int e2 = 0; e2 < 4; ++e2) back |= surface->ptex_neighbor(q, e2) == p;
        EXPECT_TRUE(back) << "ptex " << p << " edge " << e;
      }
  }
}

// Accessors that take an index check it and throw ptf::Error, never std::out_of_range or worse.
TEST(LimitSurface, IndexArgumentsAreChecked) {
  const Cage cube = test::cube();
  auto s = LimitSurface::create(cube.topology);
  double q[4][3];
  test::expect_error([&] { s->cage_quad_corners(cube.positions.data(), 6, q); },
                     ErrorCode::OutOfRange, "ptex face 6 is outside [0, 6)");
  test::expect_error([&] { s->cage_quad_corners(cube.positions.data(), -1, q); },
                     ErrorCode::OutOfRange, "ptex face -1");
  test::expect_error([&] { s->face_of_ptex(6); }, ErrorCode::OutOfRange, "ptex face 6");
  test::expect_error([&] { s->has_surface(-1); }, ErrorCode::OutOfRange, "ptex face -1");
  test::expect_error([&] { s->first_ptex_of_face(6); }, ErrorCode::OutOfRange,
                     "face 6 is outside [0, 6)");
  test::expect_error([&] { s->ptex_neighbor(0, 4); }, ErrorCode::OutOfRange,
                     "ptex edge 4 is outside [0, 4)");
  EXPECT_GE(s->ptex_neighbor(5, 3), 0);
}

TEST(LimitSurface, LiveSurfacesAreSharedByTopologyAndOptions) {
  const Cage cube = test::cube(), creased = test::creased_cube();
  LimitSurfaceCache cache;
  auto a = cache.get(cube.topology);
  auto b = cache.get(cube.topology);
  EXPECT_EQ(a, b);  // the same object: built once
  EXPECT_NE(a, cache.get(cube.topology, {8, 4}));
  EXPECT_NE(a, cache.get(creased.topology));
  CageTopology moved_crease = creased.topology;
  moved_crease.edge_sharpness[0].sharpness = 1.2345f;  // a sharpness the fixture does not use
  EXPECT_NE(cache.get(creased.topology), cache.get(moved_crease));
  // Nothing caches behind the host's back: create() builds, another cache has its own.
  EXPECT_NE(a, LimitSurface::create(cube.topology));
  EXPECT_NE(a, LimitSurfaceCache().get(cube.topology));
  EXPECT_EQ(cache.live_count(), 1u);
  // Nothing keeps a surface alive but its users.
  std::weak_ptr<const LimitSurface> weak = a;
  a.reset();
  b.reset();
  EXPECT_TRUE(weak.expired());
  EXPECT_EQ(cache.live_count(), 0u);
  EXPECT_EQ(cache.get(cube.topology).use_count(), 1);
  // The surfaces outlive their cache.
  std::shared_ptr<const LimitSurface> kept;
  {
    LimitSurfaceCache scoped;
    kept = scoped.get(cube.topology);
  }
  EXPECT_EQ(kept->ptex_face_count(), 6);
}

TEST(LimitSurface, ConcurrentCreatesOfOneTopologyShareOneSurface) {
  const Cage fan = test::fan(11);
  LimitSurfaceCache cache;
  std::shared_ptr<const LimitSurface> got[4];
  std::thread threads[4];
  for (int k = 0; k < 4; ++k)
    threads[k] = std::thread([&, k] { got[k] = cache.get(fan.topology); });
  for (std::thread& t : threads) t.join();
  for (int k = 1; k < 4; ++k) EXPECT_EQ(got[k], got[0]);
}

/// Control points from OpenSubdiv's own stencil pipeline (StencilTableFactory factorized over all
/// levels, then AppendLocalPointStencilTable), which ptframes replaced with a faster one: the
/// refiner and patch table are rebuilt here with the options limit_surface.cpp documents, smooth
/// extraordinary vertices isolated to `smooth` (the surface's own depth for them), bilinear end
/// caps when the surface has them.
std::vector<double> control_points_by_osd_stencils(const Cage& c, LimitSurfaceOptions o, int smooth,
                                                   bool bilinear_end_caps) {
  std::unique_ptr<Far::TopologyRefiner> refiner = test::reference_refiner(c.topology);
  // Semi-sharp features deeper than the option isolate to ceil(sharpness), at most 10.
  float sharpest = 0;
  for (const auto& e : c.topology.edge_sharpness)
    if (e.sharpness < 10) sharpest = std::max(sharpest, e.sharpness);
  for (const auto& v : c.topology.vertex_sharpness)
    if (v.sharpness < 10) sharpest = std::max(sharpest, v.sharpness);
  // A cage with a dart (a vertex ending a single infinitely sharp edge) isolates everything to 10.
  std::vector<int> sharp_edges(static_cast<size_t>(c.topology.vertex_count), 0);
  for (const auto& e : c.topology.edge_sharpness)
    if (e.sharpness >= 10) ++sharp_edges[size_t(e.v0)], ++sharp_edges[size_t(e.v1)];
  for (const auto& v : c.topology.vertex_sharpness)
    if (v.sharpness >= 10) sharp_edges[size_t(v.vertex)] = 0;
  const bool dart = std::count(sharp_edges.begin(), sharp_edges.end(), 1) > 0;
  const int sharp = dart ? 10 : std::max(o.isolation_level, std::min(10, int(std::ceil(sharpest))));
  Far::PatchTableFactory::Options popt(static_cast<unsigned>(sharp));
  popt.SetEndCapType(bilinear_end_caps ? Far::PatchTableFactory::Options::ENDCAP_BILINEAR_BASIS
                                       : Far::PatchTableFactory::Options::ENDCAP_GREGORY_BASIS);
  popt.useInfSharpPatch = true;
  popt.useSingleCreasePatch = false;
  popt.SetPatchPrecision<double>();
  Far::TopologyRefiner::AdaptiveOptions aopt = popt.GetRefineAdaptiveOptions();
  aopt.SetSecondaryLevel(dart ? sharp : smooth);
  refiner->RefineAdaptive(aopt);
  std::unique_ptr<Far::PatchTable> patches(Far::PatchTableFactory::Create(*refiner, popt));
  Far::StencilTableFactoryReal<double>::Options sopt;
  sopt.generateOffsets = true;
  sopt.generateControlVerts = true;
  sopt.generateIntermediateLevels = true;
  sopt.factorizeIntermediateLevels = true;
  std::unique_ptr<const Far::StencilTableReal<double>> st(
      Far::StencilTableFactoryReal<double>::Create(*refiner, sopt));
  if (const auto* local = patches->GetLocalPointStencilTable<double>();
      local && local->GetNumStencils() > 0)
    st.reset(Far::StencilTableFactoryReal<double>::AppendLocalPointStencilTable(*refiner, st.get(),
                                                                                local, true));
  std::vector<double> out;
  for (int i = 0; i < st->GetNumStencils(); ++i) {
    const auto s = st->GetStencil(i);
    double acc[3] = {0, 0, 0};
    for (int k = 0; k < s.GetSize(); ++k)
      for (int j = 0; j < 3; ++j)
        acc[j] +=
            s.GetWeights()[k] * c.positions[3 * static_cast<size_t>(s.GetVertexIndices()[k]) + j];
    out.insert(out.end(), acc, acc + 3);
  }
  return out;
}

/// A torus of triangles (every vertex extraordinary after one step) with a semi-sharp ring, an
/// infinitely sharp edge and a sharp corner: creases, Gregory end caps and deep isolation at once.
Cage creased_triangle_torus() {
  Cage quads = test::torus(6, 5);
  Cage c;
  c.positions = quads.positions;
  c.topology.vertex_count = quads.topology.vertex_count;
  for (int f = 0; f < quads.topology.face_count(); ++f) {
    const int* q = &quads.topology.face_vertices[4 * static_cast<size_t>(f)];
    c.topology.face_sizes.insert(c.topology.face_sizes.end(), {3, 3});
    c.topology.face_vertices.insert(c.topology.face_vertices.end(),
                                    {q[0], q[1], q[2], q[0], q[2], q[3]});
  }
  for (int i = 0; i < 6; ++i) c.topology.edge_sharpness.push_back({i, (i + 1) % 6, 2.5f});
  c.topology.edge_sharpness.push_back({12, 13, 10.0f});
  c.topology.vertex_sharpness.push_back({20, 3.0f});
  return c;
}

TEST(LimitSurface, ControlPointsMatchOpenSubdivStencilTables) {
  // Same subdivision rules, different order of summation: 1e-12 of the bounding-box diagonal.
  const std::pair<Cage, LimitSurfaceOptions> cases[] = {
      {test::creased_cube(), {}},     {test::fan(9), {}},
      {test::pentagon_pyramid(), {}}, {test::grid(4, 3), {}},
      {creased_triangle_torus(), {}}, {creased_triangle_torus(), {6, 3}},
      {test::torus(8, 6), {}}};
  for (const auto& [cage, options] : cases) {
    auto surface = LimitSurface::create(cage.topology, options);
    std::vector<double> ours(3 * static_cast<size_t>(surface->control_point_count()));
    surface->compute_control_points(cage.positions.data(), ours.data());
    const LimitSurfaceImpl& impl = surface_impl(*surface);
    const std::vector<double> theirs = control_points_by_osd_stencils(
        cage, options, impl.smooth_isolation, impl.bilinear_end_caps);
    // Then come the exact patches' stepped rings (limit_surface_impl.h), which OpenSubdiv has not.
    ASSERT_EQ(ours.size(), theirs.size() + 3 * static_cast<size_t>(impl.stepped_points));
    ours.resize(theirs.size());
    const double tol =
        1e-12 * bounding_box_diagonal(cage.positions.data(), cage.positions.size() / 3);
    double worst = 0;
    for (size_t i = 0; i < ours.size(); ++i) worst = std::max(worst, std::abs(ours[i] - theirs[i]));
    EXPECT_LT(worst, tol) << cage.topology.face_count() << " faces, " << ours.size() / 3
                          << " control points";
  }
}

// The full stencil table deformers of dense skins share (LimitSurfaceImpl::all_stencils) gives
// every control point the patches may read as compute_control_points does (1e-12 of the
// diagonal): refined vertices and, with Gregory end caps, the local points; with bilinear end caps
// (every one exact, its local points read by nothing) those are left empty.
TEST(LimitSurface, FullStencilTableReproducesTheControlPoints) {
  for (const Cage& cage :
       {test::uv_sphere(32, 8), test::creased_cube(), creased_triangle_torus()}) {
    auto surface = LimitSurface::create(cage.topology);
    const LimitSurfaceImpl& impl = surface_impl(*surface);
    std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
    surface->compute_control_points(cage.positions.data(), cp.data());
    const ControlStencils& all = impl.all_stencils();
    ASSERT_TRUE(impl.has_all_stencils());
    ASSERT_EQ(all.count(), impl.refined_vertices + impl.local_points);
    const double tol =
        1e-12 * bounding_box_diagonal(cage.positions.data(), cage.positions.size() / 3);
    double worst = 0;
    for (int p = 0; p < all.count(); ++p) {
      const ControlStencils::Stencil st = all[p];
      if (p >= impl.refined_vertices && impl.bilinear_end_caps) {
        EXPECT_EQ(st.size, 0) << "local point " << p;
        continue;
      }
      ASSERT_GT(st.size, 0) << p;
      for (int c = 0; c < 3; ++c) {
        double x = 0;
        for (int e = 0; e < st.size; ++e)
          x += st.weight[e] *
               double(
                   cage.positions[3 * static_cast<size_t>(st.vertex[e]) + static_cast<size_t>(c)]);
        worst =
            std::max(worst, std::abs(x - cp[3 * static_cast<size_t>(p) + static_cast<size_t>(c)]));
      }
    }
    EXPECT_LT(worst, tol) << cage.topology.face_count() << " faces";
    EXPECT_EQ(impl.bilinear_end_caps, cage.topology.edge_sharpness.empty());
  }
}

/// The end caps OpenSubdiv built for a surface: how many, and how many of them are evaluated
/// exactly (exact_patch.h) rather than by OpenSubdiv's own patch.
struct EndCaps {
  int count = 0, exact = 0, bilinear = 0, deepest_inexact = -1;
};
EndCaps end_caps(const LimitSurfaceImpl& m) {
  EndCaps e;
  const Far::PatchTable& pt = *m.patches;
  int global = 0;
  for (int a = 0; a < pt.GetNumPatchArrays(); ++a) {
    const Far::PatchDescriptor::Type type = pt.GetPatchArrayDescriptor(a).GetType();
    for (int j = 0; j < pt.GetNumPatches(a); ++j, ++global) {
      if (type == Far::PatchDescriptor::REGULAR) continue;
      ++e.count;
      e.bilinear += type == Far::PatchDescriptor::QUADS;
      if (m.exact_of_patch[static_cast<size_t>(global)] >= 0)
        ++e.exact;
      else
        e.deepest_inexact = std::max(e.deepest_inexact, int(pt.GetPatchParam(a, j).GetDepth()));
    }
  }
  return e;
}

TEST(LimitSurface, BilinearEndCapsOnlyWhereEveryEndCapIsExact) {
  // OpenSubdiv's bilinear end caps only mark where the exact patches go: a surface keeps them only
  // when every one is evaluated exactly, else it is built again with Gregory end caps at the same
  // depth (a bilinear patch would approximate the surface at any depth).
  const std::pair<const char*, Cage> exact[] = {{"cube", test::cube()},
                                                {"fan(9)", test::fan(9)},
                                                {"pentagon pyramid", test::pentagon_pyramid()},
                                                {"UV sphere 16x8", test::uv_sphere(16, 8)},
                                                {"UV sphere 64x32", test::uv_sphere(64, 32)},
                                                {"back to back", test::back_to_back()}};
  for (const auto& [name, cage] : exact) {
    const auto surface = LimitSurface::create(cage.topology);
    const LimitSurfaceImpl& m = surface_impl(*surface);
    const EndCaps e = end_caps(m);
    EXPECT_TRUE(m.bilinear_end_caps) << name;
    EXPECT_GT(e.count, 0) << name;
    EXPECT_EQ(e.exact, e.count) << name;
    EXPECT_EQ(e.bilinear, e.count) << name;
  }
  // Every valence goes to depth 2. Valence 64 has a deeper copy at depth 6 (per-frame cost
  // beside the poles, for skins dense there), or the smooth level when shallower, with every end
  // cap exact too; valence 16 has none.
  const auto poles64 = LimitSurface::create(test::uv_sphere(64, 32).topology);
  const auto poles16 = LimitSurface::create(test::uv_sphere(16, 8).topology);
  EXPECT_EQ(surface_impl(*poles64).smooth_isolation, 2);
  ASSERT_TRUE(surface_impl(*poles64).deeper());
  {
    const LimitSurfaceImpl& deep = surface_impl(*surface_impl(*poles64).deeper());
    const EndCaps e = end_caps(deep);
    EXPECT_EQ(deep.smooth_isolation, 6);
    EXPECT_TRUE(deep.bilinear_end_caps);
    EXPECT_EQ(e.exact, e.count);
    EXPECT_EQ(deep.ptex_to_face.size(), surface_impl(*poles64).ptex_to_face.size());
    EXPECT_TRUE(deep.options == poles64->options());
  }
  LimitSurfaceOptions shallower;
  shallower.smooth_level = 4;
  const auto poles64_at4 = LimitSurface::create(test::uv_sphere(64, 32).topology, shallower);
  EXPECT_EQ(surface_impl(*poles64_at4).smooth_isolation, 2);
  EXPECT_EQ(surface_impl(*surface_impl(*poles64_at4).deeper()).smooth_isolation, 4);
  EXPECT_EQ(surface_impl(*poles16).smooth_isolation, 2);
  EXPECT_FALSE(surface_impl(*poles16).deeper());
  // The bow tie's apex is non-manifold: OpenSubdiv isolates it to depth 8 as a sharp feature and
  // no exact patch covers it, so the bilinear attempt is dropped for Gregory end caps at depth 2.
  {
    const auto surface = LimitSurface::create(test::bow_tie().topology);
    const LimitSurfaceImpl& m = surface_impl(*surface);
    const EndCaps e = end_caps(m);
    EXPECT_FALSE(m.bilinear_end_caps);
    EXPECT_EQ(m.smooth_isolation, 2);
    EXPECT_EQ(e.bilinear, 0);
    EXPECT_LT(e.exact, e.count);
    EXPECT_GE(e.deepest_inexact, 8);
  }
  // Infinitely sharp creases: Gregory end caps from the start.
  {
    const auto surface = LimitSurface::create(test::creased_cube().topology);
    const LimitSurfaceImpl& m = surface_impl(*surface);
    EXPECT_FALSE(m.bilinear_end_caps);
    EXPECT_EQ(end_caps(m).bilinear, 0);
  }
}

TEST(LimitSurface, StencilsAreTheSameForAnyThreadCount) {
  // The stencils are factorized in parallel chunks: a surface built on one thread and one built
  // on all of them give the same control points bit for bit.
  const Cage cage = creased_triangle_torus();
  const auto control_points = [&] {
    auto surface = LimitSurface::create(cage.topology);
    std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
    surface->compute_control_points(cage.positions.data(), cp.data());
    return cp;  // the surface dies here, so the next call builds a new one
  };
  std::vector<double> serial;
  {
    tbb::global_control one(tbb::global_control::max_allowed_parallelism, 1);
    serial = control_points();
  }
  const std::vector<double> parallel = control_points();
  ASSERT_GT(serial.size(), 3u * 3 * 4096) << "too few control points for several chunks";
  EXPECT_EQ(serial, parallel);
}

TEST(LimitSurface, RejectsBadIsolationLevel) {
  EXPECT_THROW(LimitSurface::create(test::cube().topology, {0}), Error);
  EXPECT_THROW(LimitSurface::create(test::cube().topology, {11}), Error);
  EXPECT_THROW(LimitSurface::create(test::cube().topology, {4, 5}), Error);
  EXPECT_THROW(LimitSurface::create(test::cube().topology, {4, 0}), Error);
}

}  // namespace
}  // namespace ptf
