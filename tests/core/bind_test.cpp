// Binding accuracy: the bound point's distance exceeds the true minimum distance to the limit
// surface by at most 1e-4 of the cage's bounding-box diagonal. The reference minimum is a
// brute-force search over a dense limit tessellation (64x64 samples per ptex face), independent of
// the Embree index and the Newton refinement.
#include <gtest/gtest.h>

#include <cmath>

#include "fixtures.h"
#include "ptframes/bind_table.h"
#include "ptframes/deformer.h"
#include "ptframes/error.h"
#include "ptframes/limit_surface.h"

namespace ptf {
namespace {

struct DenseLimit {
  std::vector<double> points;  // every sample of every ptex face
  explicit DenseLimit(const Cage& cage, int n = 64) {
    auto s = LimitSurface::create(cage.topology);
    std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
    s->compute_control_points(cage.positions.data(), cp.data());
    for (int p = 0; p < s->ptex_face_count(); ++p)
      for (int j = 0; j <= n; ++j)
        for (int i = 0; i <= n; ++i) {
          SurfaceSample x;
          s->evaluate(cp.data(), {p, double(i) / n, double(j) / n}, x);
          points.insert(points.end(), {x.P[0], x.P[1], x.P[2]});
        }
  }
  double min_distance(const float* q) const {
    double best = INFINITY;
    for (size_t i = 0; i < points.size(); i += 3) {
      const double d[3] = {points[i] - q[0], points[i + 1] - q[1], points[i + 2] - q[2]};
      best = std::min(best, d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    }
    return std::sqrt(best);
  }
};

/// Worst excess (bound distance - brute-force distance) over the skin, relative to the diagonal.
double worst_excess(const Cage& cage, const std::vector<float>& skin) {
  const BindTable t = test::bind_cage(cage, skin);
  auto s = LimitSurface::create(cage.topology);
  std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
  s->compute_control_points(cage.positions.data(), cp.data());
  const DenseLimit dense(cage);
  double worst = -INFINITY;
  for (size_t i = 0; i < t.skin_vertex_count(); ++i) {
    const BoundLocation& l = t.locations()[i];
    EXPECT_GE(l.ptex_face, 0);
    SurfaceSample x;
    s->evaluate(cp.data(), {l.ptex_face, l.u, l.v}, x);
    const double d[3] = {x.P[0] - skin[3 * i], x.P[1] - skin[3 * i + 1], x.P[2] - skin[3 * i + 2]};
    const double bound = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    worst = std::max(worst, bound - dense.min_distance(&skin[3 * i]));
  }
  return worst / bounding_box_diagonal(cage.positions.data(), cage.positions.size() / 3);
}

constexpr double kBindAccuracy = 1e-4;  // of the bounding-box diagonal

TEST(Bind, SkinsBoundToOneCageShareItsLimitSurface) {
  // A TD binding many skins to one affector: while a binding's surface is alive (a Deformer holds
  // it), the next bind to the same cage gets it from the host's cache instead of building it again.
  const Cage cage = test::creased_cube();
  BindInputs in;
  in.cage_positions = cage.positions;
  LimitSurfaceCache cache;
  std::shared_ptr<const LimitSurface> first = cache.get(cage.topology);
  ptf::bind(*first, test::random_points_around(cage, 200, 0.1, 31), in);
  std::shared_ptr<const LimitSurface> second = cache.get(cage.topology);
  const BindTable t = ptf::bind(*second, test::random_points_around(cage, 300, 0.1, 32), in);
  EXPECT_EQ(first, second);
  EXPECT_EQ(t.skin_vertex_count(), 300u);
}

TEST(Bind, ClosestPointOnCubeWithExtraordinaryVertices) {
  const Cage c = test::cube();
  EXPECT_LT(worst_excess(c, test::random_points_around(c, 300, 0.2, 1)), kBindAccuracy);
}
TEST(Bind, ClosestPointOnCreasedCube) {
  const Cage c = test::creased_cube();
  EXPECT_LT(worst_excess(c, test::random_points_around(c, 300, 0.2, 2)), kBindAccuracy);
}
TEST(Bind, ClosestPointOnOpenGrid) {
  const Cage c = test::grid(4, 3);
  EXPECT_LT(worst_excess(c, test::random_points_around(c, 300, 0.2, 3)), kBindAccuracy);
}
TEST(Bind, ClosestPointOnTorus) {
  const Cage c = test::torus(10, 6);
  EXPECT_LT(worst_excess(c, test::random_points_around(c, 300, 0.1, 4)), kBindAccuracy);
}
TEST(Bind, ClosestPointOnNgonAndTriangles) {
  const Cage c = test::pentagon_pyramid();
  EXPECT_LT(worst_excess(c, test::random_points_around(c, 300, 0.2, 5)), kBindAccuracy);
}
TEST(Bind, ClosestPointOnHighValenceFan) {
  const Cage c = test::fan(9);
  EXPECT_LT(worst_excess(c, test::random_points_around(c, 300, 0.2, 6)), kBindAccuracy);
}

TEST(Bind, PointsOnTheSurfaceBindToThemselves) {
  // A skin made of limit points binds at distance ~0 (Newton converges to the point itself).
  const Cage c = test::cube();
  auto s = LimitSurface::create(c.topology);
  std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
  s->compute_control_points(c.positions.data(), cp.data());
  std::vector<float> skin;
  for (int p = 0; p < s->ptex_face_count(); ++p)
    for (double u : {0.0, 0.13, 0.5, 0.91})
      for (double v : {0.0, 0.37, 0.77}) {
        SurfaceSample x;
        s->evaluate(cp.data(), {p, u, v}, x);
        skin.insert(skin.end(), {float(x.P[0]), float(x.P[1]), float(x.P[2])});
      }
  const BindTable t = test::bind_cage(c, skin);
  for (size_t i = 0; i < t.skin_vertex_count(); ++i) {
    SurfaceSample x;
    const BoundLocation& l = t.locations()[i];
    s->evaluate(cp.data(), {l.ptex_face, l.u, l.v}, x);
    const double d =
        std::sqrt(std::pow(x.P[0] - skin[3 * i], 2) + std::pow(x.P[1] - skin[3 * i + 1], 2) +
                  std::pow(x.P[2] - skin[3 * i + 2], 2));
    EXPECT_LT(d, 1e-5) << "vertex " << i;
  }
}

// A vertex whose closest point lies on a ptex border is a minimum of both faces; it binds to the
// lower-numbered one whatever face the search started in (frames take their tangent from the
// face's parametrization, so the choice shows in the deformation). Convex cages, points 0.05
// outside along the normal of border points, away from corners.
TEST(Bind, BorderVerticesBindToTheLowerPtexFace) {
  for (const Cage& c : {test::cube(), test::pentagon_pyramid()}) {
    auto s = LimitSurface::create(c.topology);
    std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
    s->compute_control_points(c.positions.data(), cp.data());
    std::vector<float> skin;
    std::vector<int> want;
    for (int p = 0; p < s->ptex_face_count(); ++p)
      for (int e = 0; e < 4; ++e) {
        const int q = s->ptex_neighbor(p, e);
        if (q < 0) continue;
        for (double a : {0.3, 0.55, 0.8}) {
          const double uv[4][2] = {{a, 0}, {1, a}, {1 - a, 1}, {0, 1 - a}};
          SurfaceSample x;
          s->evaluate(cp.data(), {p, uv[e][0], uv[e][1]}, x);
          double n[3] = {x.Du[1] * x.Dv[2] - x.Du[2] * x.Dv[1],
                         x.Du[2] * x.Dv[0] - x.Du[0] * x.Dv[2],
                         x.Du[0] * x.Dv[1] - x.Du[1] * x.Dv[0]};
          const double len = std::sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
          for (int k = 0; k < 3; ++k) skin.push_back(float(x.P[k] + 0.05 * n[k] / len));
          want.push_back(std::min(p, q));
        }
      }
    const BindTable t = test::bind_cage(c, skin);
    for (size_t i = 0; i < want.size(); ++i)
      EXPECT_EQ(t.locations()[i].ptex_face, want[i]) << "vertex " << i;
  }
}

// The tessellation only seeds the search: every rate, the automatic one included, finds the same
// closest points (distances equal to 1e-6 of the diagonal; locations may differ only where two
// points are equally close).
TEST(Bind, TessellationRateChangesCostNotResult) {
  for (const Cage& c : {test::torus(10, 6), test::pentagon_pyramid(), test::creased_cube()}) {
    const std::vector<float> skin = test::random_points_around(c, 500, 0.2, 17);
    auto s = LimitSurface::create(c.topology);
    std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
    s->compute_control_points(c.positions.data(), cp.data());
    auto distances = [&](int rate) {
      BindOptions o;
      o.tessellation_rate = rate;
      const BindTable t = test::bind_cage(c, skin, {}, o);
      std::vector<double> d;
      for (size_t i = 0; i < t.skin_vertex_count(); ++i) {
        const BoundLocation& l = t.locations()[i];
        SurfaceSample x;
        s->evaluate(cp.data(), {l.ptex_face, l.u, l.v}, x);
        d.push_back(std::sqrt(std::pow(x.P[0] - skin[3 * i], 2) +
                              std::pow(x.P[1] - skin[3 * i + 1], 2) +
                              std::pow(x.P[2] - skin[3 * i + 2], 2)));
      }
      return d;
    };
    const double diag = bounding_box_diagonal(c.positions.data(), c.positions.size() / 3);
    const std::vector<double> want = distances(8);
    for (int rate : {0, 1, 2, 4}) {
      const std::vector<double> got = distances(rate);
      for (size_t i = 0; i < want.size(); ++i)
        ASSERT_NEAR(got[i], want[i], 1e-6 * diag) << "rate " << rate << " vertex " << i;
    }
  }
}

// Found by fuzz_affector: a quad with two coincident corners has tessellation triangles with a
// zero-length edge, whose closest point came out NaN and left a vertex silently unbound.
TEST(Bind, QuadWithCoincidentCornersBindsEveryVertex) {
  Cage c;
  c.positions = {-1, -1, -1, -1, -1, -1, 4, 6, 0, -1, -1, 6};
  c.topology.vertex_count = 4;
  c.topology.face_sizes = {4};
  c.topology.face_vertices = {0, 1, 2, 3};
  c.topology.boundary = BoundaryInterpolation::EdgeAndCorner;
  const std::vector<float> skin = {0, 0, 0, -1, -1, -1, -2, -2, -2, 10, -40, 0, 12, 10, 8};
  LimitSurfaceOptions so;
  so.isolation_level = 4;
  so.smooth_level = 3;
  BindOptions o;
  for (int rate : {1, 2, 4}) {
    o.tessellation_rate = rate;
    const BindTable t = test::bind_cage(c, skin, {}, o, so);
    for (size_t i = 0; i < t.skin_vertex_count(); ++i) {
      const BoundLocation& l = t.locations()[i];
      EXPECT_EQ(l.ptex_face, 0) << "rate " << rate << " vertex " << i;
      EXPECT_TRUE(std::isfinite(l.u) && std::isfinite(l.v)) << "rate " << rate << " vertex " << i;
    }
  }
  EXPECT_LT(worst_excess(c, skin), kBindAccuracy);
}

TEST(Bind, FarAwayVerticesStillBind) {
  const Cage c = test::cube();
  const std::vector<float> skin = {1e6f, 2e6f, -3e6f, 0.f, 0.f, 1e7f};
  const BindTable t = test::bind_cage(c, skin);
  EXPECT_EQ(t.unbound_count(), 0u);
  for (const BoundLocation& l : t.locations()) {
    EXPECT_TRUE(std::isfinite(l.u) && std::isfinite(l.v));
  }
}

TEST(Bind, MaxDistanceLeavesFarVerticesUnbound) {
  const Cage c = test::cube();
  const std::vector<float> skin = {0.f, 0.f, 1.1f, 0.f, 0.f, 5.f};
  BindOptions o;
  o.max_distance = 1.0;
  const BindTable t = test::bind_cage(c, skin, {}, o);
  EXPECT_GE(t.locations()[0].ptex_face, 0);
  EXPECT_EQ(t.locations()[1].ptex_face, -1);
  EXPECT_EQ(t.unbound_count(), 1u);
}

TEST(Bind, FrameTypeAndWeightsAreStored) {
  const Cage c = test::cube();
  const std::vector<float> skin = {0.f, 0.f, 1.1f, 0.3f, 0.f, 1.2f};
  BindOptions o;
  o.default_weights = frame_type_weights(FrameType::Poly);
  BindTable t = test::bind_cage(c, skin, {}, o);
  EXPECT_EQ(t.translation_weights(), (std::vector<float>{1.f, 1.f}));
  EXPECT_EQ(t.rotation_weights(), (std::vector<float>{1.f, 1.f}));
  const std::vector<float> tw = {0.25f, 0.5f};
  BindInputs in;
  in.translation_weights = tw;
  t = test::bind_cage(c, skin, in, o);
  EXPECT_EQ(t.translation_weights(), tw);
}

TEST(Bind, ProgressReachesOneAndCanCancel) {
  const Cage c = test::cube();
  const std::vector<float> skin = test::random_points_around(c, 10000, 0.1, 7);
  BindInputs in;
  double last = 0;
  in.progress = [&](double f) {
    EXPECT_GE(f, last);
    last = f;
    return true;
  };
  test::bind_cage(c, skin, in);
  EXPECT_DOUBLE_EQ(last, 1.0);
  in.progress = [](double) { return false; };
  try {
    test::bind_cage(c, skin, in);
    FAIL() << "cancel ignored";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::Cancelled);
  }
}

using test::expect_error;

TEST(BindBadInput, EmptySkin) {
  expect_error([] { test::bind_cage(test::cube(), std::vector<float>{}); }, ErrorCode::EmptyMesh,
               "skin has no vertices");
}
TEST(BindBadInput, NonFiniteSkin) {
  const std::vector<float> skin = {0.f, 0.f, 0.f, 0.f, NAN, 0.f};
  expect_error([&] { test::bind_cage(test::cube(), skin); }, ErrorCode::NonFinite, "skin vertex 1");
}
TEST(BindBadInput, HugeCoordinates) {
  // Found by fuzz_bind_data: finite but huge coordinates overflowed the frame math into NaN.
  const std::vector<float> skin = {0.f, 0.f, 2.1e38f};
  expect_error([&] { test::bind_cage(test::cube(), skin); }, ErrorCode::OutOfRange,
               "skin vertex 0 has a coordinate of 2.1e+38, beyond +-1e9");
  Cage c = test::cube();
  c.positions[5] = -3e9f;
  expect_error(
      [&] {
        test::bind_cage(c, std::vector<float>{0, 0, 0});
      },
      ErrorCode::OutOfRange, "affector vertex 1 has a coordinate");
  // The largest accepted scale still binds and deforms to finite values.
  Cage big = test::cube();
  for (float& x : big.positions) x *= 1e8f;
  const std::vector<float> far = {0.f, 0.f, 9e8f, 1e8f, -1e8f, 5e8f};
  auto t = std::make_shared<BindTable>(test::bind_cage(big, far));
  DeformInputs in;
  in.cage_positions = big.positions;
  std::vector<float> out(far.size());
  Deformer(t, test::surface_of(*t)).deform(in, out);
  for (float x : out) EXPECT_TRUE(std::isfinite(x));
}

TEST(BindBadInput, BadCage) {
  Cage c = test::cube();
  c.positions[0] = INFINITY;
  expect_error(
      [&] {
        test::bind_cage(c, std::vector<float>{0, 0, 0});
      },
      ErrorCode::NonFinite, "affector vertex 0");
}
TEST(BindBadInput, WeightsOfWrongLength) {
  const std::vector<float> skin = {0.f, 0.f, 2.f}, w = {0.5f, 0.5f};
  BindInputs in;
  in.rotation_weights = w;
  expect_error([&] { test::bind_cage(test::cube(), skin, in); }, ErrorCode::SizeMismatch,
               "2 rotation weights for 1 skin vertices");
}
TEST(BindBadInput, WeightsOutOfRange) {
  const std::vector<float> skin = {0.f, 0.f, 2.f, 1.f, 1.f, 2.f}, w = {0.5f, 1.5f};
  BindInputs in;
  in.translation_weights = w;
  expect_error([&] { test::bind_cage(test::cube(), skin, in); }, ErrorCode::OutOfRange,
               "translation weight of skin vertex 1 is outside [0, 1]");
  const std::vector<float> nan_w = {NAN, 0.f};
  in.translation_weights = nan_w;
  expect_error([&] { test::bind_cage(test::cube(), skin, in); }, ErrorCode::OutOfRange,
               "skin vertex 0");
}
TEST(BindBadInput, BadOptions) {
  const std::vector<float> skin = {0.f, 0.f, 2.f};
  BindOptions o;
  o.tessellation_rate = -1;  // 0 is automatic
  expect_error([&] { test::bind_cage(test::cube(), skin, {}, o); }, ErrorCode::OutOfRange,
               "tessellation rate -1 is outside [0, 64]");
  o.tessellation_rate = 65;
  expect_error([&] { test::bind_cage(test::cube(), skin, {}, o); }, ErrorCode::OutOfRange,
               "tessellation rate 65");
  o = {};
  o.max_distance = NAN;
  expect_error([&] { test::bind_cage(test::cube(), skin, {}, o); }, ErrorCode::OutOfRange,
               "max distance");
}

TEST(BindBadInput, SkinFacesOutOfRange) {
  const std::vector<float> skin = {0.f, 0.f, 2.f, 1.f, 0.f, 2.f, 0.f, 1.f, 2.f};
  const std::vector<int> sizes = {3}, verts = {0, 1, 3};
  BindInputs in;
  in.skin_face_sizes = sizes;
  in.skin_face_vertices = verts;
  expect_error([&] { test::bind_cage(test::cube(), skin, in); }, ErrorCode::InvalidFace,
               "skin face uses vertex 3, out of range [0, 3)");
}

// A hole has no surface: a skin around it binds to the faces around the hole, never to it, and
// deforms (rest pose within 1e-5 of the diagonal); a search that walks onto the hole's border stops
// there. The same with boundary interpolation None on an open grid (its boundary faces are holes).
TEST(Bind, NothingBindsToAHole) {
  Cage holed = test::cube();
  holed.topology.holes = {1};  // the top face
  Cage open = test::grid(6, 5);
  open.topology.boundary = BoundaryInterpolation::None;
  for (const Cage& cage : {holed, open}) {
    const std::vector<float> skin = test::random_points_around(cage, 500, 0.1, 17);
    auto table = std::make_shared<BindTable>(test::bind_cage(cage, skin));
    auto surface = LimitSurface::create(cage.topology);
    int on_holes = 0, bound = 0;
    for (const BoundLocation& l : table->locations()) {
      if (l.ptex_face < 0) continue;
      ++bound;
      on_holes += !surface->has_surface(l.ptex_face);
    }
    EXPECT_EQ(bound, 500);
    EXPECT_EQ(on_holes, 0);
    int without = 0;
    for (int p = 0; p < surface->ptex_face_count(); ++p) without += !surface->has_surface(p);
    EXPECT_GT(without, 0);
    const Deformer d(table, test::surface_of(*table));
    std::vector<float> out(skin.size());
    DeformInputs in;
    in.cage_positions = cage.positions;
    d.deform(in, out);
    EXPECT_LT(test::max_distance(out, skin),
              1e-5 * bounding_box_diagonal(cage.positions.data(), cage.positions.size() / 3));
  }
}

TEST(Bind, HoleListsAreValidated) {
  Cage c = test::cube();
  c.topology.holes = {2, 2};
  test::expect_error([&] { validate_topology(c.topology); }, ErrorCode::InvalidFace,
                     "listed once each in ascending order");
  c.topology.holes = {0, 1, 2, 3, 4, 5};
  test::expect_error([&] { validate_topology(c.topology); }, ErrorCode::EmptyMesh,
                     "every affector face is a hole");
}

}  // namespace
}  // namespace ptf
