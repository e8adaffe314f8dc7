// Deformation properties: rest pose identity, rigid motion, weights after binding, strength and
// influence, thread determinism, and validation before any write.
#include "ptframes/deformer.h"

#include <gtest/gtest.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <random>
#include <thread>

#include "fixtures.h"
#include "ptframes/error.h"

namespace ptf {
namespace {

double diag_of(const Cage& c) {
  return bounding_box_diagonal(c.positions.data(), c.positions.size() / 3);
}

std::vector<float> deform(const Deformer& d, const std::vector<float>& cage, DeformInputs in = {}) {
  in.cage_positions = cage;
  std::vector<float> out(3 * d.table().skin_vertex_count());
  d.deform(in, out);
  return out;
}

struct Scene {
  Cage cage;
  std::vector<float> skin;
};

std::vector<Scene> scenes() {
  std::vector<Scene> s;
  // Sparse skins: most vertices near extraordinary vertices go through the stencil groups.
  for (const Cage& c : {test::cube(), test::creased_cube(), test::grid(4, 3), test::torus(10, 6),
                        test::pentagon_pyramid(), test::fan(9), test::uv_sphere(24, 8),
                        test::back_to_back(), test::fin(), test::bow_tie(), test::flipped_grid(),
                        test::repeated_vertex_faces(), test::cube_with_loose_vertex()})
    s.push_back({c, test::random_points_around(c, 400, 0.15, 11)});
  return s;
}

/// Largest coordinate distance between deformed positions `out` and the limit surface of the
/// posed cage at their bound locations (for skins on the limit surface with LIMIT frames).
double off_posed_limit(const LimitSurface& s, const std::vector<float>& posed, const BindTable& t,
                       const std::vector<float>& out) {
  std::vector<double> cp(3 * static_cast<size_t>(s.control_point_count()));
  s.compute_control_points(posed.data(), cp.data());
  double worst = 0;
  for (size_t i = 0; i < t.skin_vertex_count(); ++i) {
    const BoundLocation& l = t.locations()[i];
    SurfaceSample x;
    s.evaluate(cp.data(), {l.ptex_face, l.u, l.v}, x);
    for (int c = 0; c < 3; ++c) worst = std::max(worst, std::abs(x.P[c] - out[3 * i + c]));
  }
  return worst;
}

/// Appends the limit position of surface `s` (control points cp) at `at` to skin.
void append_limit_point(const LimitSurface& s, const std::vector<double>& cp,
                        const SurfaceLocation& at, std::vector<float>& skin) {
  SurfaceSample x;
  s.evaluate(cp.data(), at, x);
  skin.insert(skin.end(), {float(x.P[0]), float(x.P[1]), float(x.P[2])});
}

/// A binding of `skin` whose default weights are LIMIT frames: for a skin on the limit surface
/// every offset is zero, so deformed positions are posed limit positions.
std::shared_ptr<BindTable> bind_with_limit_frames(const Cage& cage,
                                                  const std::vector<float>& skin) {
  BindOptions o;
  o.default_weights = frame_type_weights(FrameType::Limit);
  return std::make_shared<BindTable>(test::bind_cage(cage, skin, {}, o));
}

/// Positions moved by normal noise of deviation sigma.
std::vector<float> jittered(std::vector<float> x, std::mt19937& rng, float sigma) {
  std::normal_distribution<float> g(0, sigma);
  for (float& c : x) c += g(rng);
  return x;
}

/// `count` points of limit surface s (control points cp) at uniformly random ptex locations.
std::vector<float> random_limit_skin(const LimitSurface& s, const std::vector<double>& cp,
                                     int count, std::mt19937& rng) {
  std::uniform_int_distribution<int> face(0, s.ptex_face_count() - 1);
  std::uniform_real_distribution<double> any(0.0, 1.0);
  std::vector<float> skin;
  for (int i = 0; i < count; ++i) append_limit_point(s, cp, {face(rng), any(rng), any(rng)}, skin);
  return skin;
}

/// The deform of `posed` on 1, 2 and 8 threads, checked bit-identical; the one-thread result.
std::vector<float> deform_on_every_thread_count(const Deformer& d, const std::vector<float>& posed,
                                                const DeformInputs& in = {}) {
  std::vector<std::vector<float>> results;
  for (int threads : {1, 2, 8}) {
    tbb::task_arena arena(threads);
    arena.execute([&] { results.push_back(deform(d, posed, in)); });
  }
  for (size_t k = 1; k < results.size(); ++k)
    EXPECT_EQ(std::memcmp(results[0].data(), results[k].data(), results[0].size() * 4), 0)
        << "thread count " << (k == 1 ? 2 : 8);
  return results[0];
}

// Rest pose: v' == v_in within 1e-5 of the bounding-box diagonal (float rounding of the frames).
constexpr double kRestTolerance = 1e-5;

TEST(Deformer, RestPoseReproducesInputForEveryFrameType) {
  for (const Scene& sc : scenes())
    for (FrameType type : {FrameType::Poly, FrameType::Limit, FrameType::PolyTranslation}) {
      BindOptions o;
      o.default_weights = frame_type_weights(type);
      auto t = std::make_shared<BindTable>(test::bind_cage(sc.cage, sc.skin, {}, o));
      const Deformer d(t, test::surface_of(*t));
      EXPECT_LT(test::max_distance(deform(d, sc.cage.positions), sc.skin),
                kRestTolerance * diag_of(sc.cage))
          << frame_type_name(type);
    }
}

TEST(Deformer, RestPoseReproducesInputForRandomWeights) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> u(0, 1);
  for (const Scene& sc : scenes()) {
    auto t = std::make_shared<BindTable>(test::bind_cage(sc.cage, sc.skin));
    const Deformer d(t, test::surface_of(*t));
    std::vector<float> tw(t->skin_vertex_count()), rw(tw.size());
    for (float& x : tw) x = u(rng);
    for (float& x : rw) x = u(rng);
    DeformInputs in;
    in.translation_weights = tw;
    in.rotation_weights = rw;
    EXPECT_LT(test::max_distance(deform(d, sc.cage.positions, in), sc.skin),
              kRestTolerance * diag_of(sc.cage));
  }
}

// Rigid motion: a random rotation + translation of the cage moves the skin by the same motion,
// within 1e-5 of the diagonal (float frames and positions; translations up to 3 diagonals).
TEST(Deformer, RigidMotionOfCageMovesSkinRigidly) {
  std::mt19937 rng(17);
  std::uniform_real_distribution<float> u(0, 1);
  const std::vector<Scene> scenes_ = scenes();
  for (const Scene& sc : scenes_) {
    auto t = std::make_shared<BindTable>(test::bind_cage(sc.cage, sc.skin));
    const Deformer d(t, test::surface_of(*t));
    std::vector<float> tw(t->skin_vertex_count()), rw(tw.size());
    for (float& x : tw) x = u(rng);
    for (float& x : rw) x = u(rng);
    for (int trial = 0; trial < 3; ++trial) {
      double R[3][3], tr[3];
      test::random_rigid(rng, R, tr, 3 * diag_of(sc.cage));
      std::vector<float> cage = sc.cage.positions, expected = sc.skin;
      test::apply_rigid(cage, R, tr);
      test::apply_rigid(expected, R, tr);
      for (int mode = 0; mode < 4; ++mode) {
        DeformInputs in;
        if (mode == 0) in.translation_weights = tw, in.rotation_weights = rw;
        const std::vector<float> frame_t(tw.size(), mode == 1 || mode == 3 ? 1.f : 0.f);
        const std::vector<float> frame_r(tw.size(), mode == 1 ? 1.f : 0.f);
        if (mode > 0) in.translation_weights = frame_t, in.rotation_weights = frame_r;
        EXPECT_LT(test::max_distance(deform(d, cage, in), expected), 1e-5 * diag_of(sc.cage))
            << "mode " << mode << ", scene " << &sc - scenes_.data();
      }
    }
  }
}

// Faces back to back fold over at their shared rim, where the derivative across the rim vanishes:
// there the exact evaluation leaves only rounding (|Dv| ~ 1e-15 against |Du| ~ 0.1), whose
// direction a rigid motion changes at will. Skin bound on the rim must still move rigidly, i.e.
// its frame must come from a well-conditioned rule, chosen from rotation-invariant quantities.
TEST(Deformer, SkinOnAFoldMovesRigidly) {
  const Cage cage = test::back_to_back();
  const auto surface = LimitSurface::create(cage.topology);
  std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
  surface->compute_control_points(cage.positions.data(), cp.data());
  const double diag = diag_of(cage);
  std::vector<float> skin;
  for (int p = 0; p < surface->ptex_face_count(); ++p)
    for (int k = 0; k <= 16; ++k)
      for (const SurfaceLocation at :
           {SurfaceLocation{p, k / 16.0, 0}, SurfaceLocation{p, 0, k / 16.0}}) {
        SurfaceSample s;
        surface->evaluate(cp.data(), at, s);
        // Off the plane of the cage by 2 % of the diagonal: bound to the rim or next to it.
        for (double side : {-0.02, 0.02})
          skin.insert(skin.end(), {float(s.P[0]), float(s.P[1] + side * diag), float(s.P[2])});
      }
  std::mt19937 rng(29);
  for (FrameType type : {FrameType::Limit, FrameType::PolyTranslation}) {
    BindOptions o;
    o.default_weights = frame_type_weights(type);
    auto t = std::make_shared<BindTable>(test::bind_cage(cage, skin, {}, o));
    const Deformer d(t, test::surface_of(*t));
    for (int trial = 0; trial < 8; ++trial) {
      double R[3][3], tr[3];
      test::random_rigid(rng, R, tr, 3 * diag);
      std::vector<float> moved = cage.positions, expected = skin;
      test::apply_rigid(moved, R, tr);
      test::apply_rigid(expected, R, tr);
      EXPECT_LT(test::max_distance(deform(d, moved), expected), 1e-5 * diag)
          << frame_type_name(type) << ", motion " << trial;
    }
  }
}

TEST(Deformer, WeightsChangeWithoutRebinding) {
  const Cage cage = test::brow_strip(6, 0.0);
  const PolyMesh skin = test::skin_grid(0.5, 5.5, 20, 0.2, 1.8, 8, 0.3);
  BindOptions poly_options;
  poly_options.default_weights = frame_type_weights(FrameType::Poly);
  auto poly_table =
      std::make_shared<BindTable>(test::bind_cage(cage, skin.positions, {}, poly_options));
  auto pt_table = std::make_shared<BindTable>(test::bind_cage(cage, skin.positions));
  const Cage posed = test::brow_strip(6, 1.0);
  const Deformer poly(poly_table, test::surface_of(*poly_table)),
      pt(pt_table, test::surface_of(*pt_table));
  // Overriding the bound POLY weights with POLY_TRANSLATION's equals binding with them.
  const std::vector<float> ones(poly_table->skin_vertex_count(), 1.f), zeros(ones.size(), 0.f);
  DeformInputs in;
  in.translation_weights = ones;
  in.rotation_weights = zeros;
  const auto overridden = deform(poly, posed.positions, in);
  const auto bound_pt = deform(pt, posed.positions);
  EXPECT_EQ(overridden, bound_pt);
  EXPECT_GT(test::max_distance(deform(poly, posed.positions), bound_pt), 1e-3);
}

TEST(Deformer, StrengthAndInfluenceBlendWithInput) {
  const Cage cage = test::cube();
  const std::vector<float> skin = test::random_points_around(cage, 50, 0.1, 3);
  auto t = std::make_shared<BindTable>(test::bind_cage(cage, skin));
  const Deformer d(t, test::surface_of(*t));
  std::vector<float> moved = cage.positions;
  for (size_t i = 0; i < moved.size(); i += 3) moved[i] += 1.0f;  // translate the cage by +x
  DeformInputs in;
  in.strength = 0.25f;
  auto out = deform(d, moved, in);
  for (size_t i = 0; i < skin.size(); i += 3) EXPECT_NEAR(out[i], skin[i] + 0.25f, 1e-5);
  std::vector<float> influence(t->skin_vertex_count(), 0.f);
  influence[0] = 1.f;
  in = {};
  in.influence = influence;
  out = deform(d, moved, in);
  EXPECT_NEAR(out[0], skin[0] + 1.0f, 1e-5);
  for (size_t i = 3; i < skin.size(); ++i) EXPECT_EQ(out[i], skin[i]);
}

// One rigid motion A drives both the skin's input (an upstream deformer such as an armature) and
// the cage. Offsets from the input apply A twice; offsets from the bind-time skin follow A once.
TEST(Deformer, OffsetSourceDecidesHowUpstreamMotionComposes) {
  const Cage cage = test::torus(8, 6);
  const std::vector<float> skin = test::random_points_around(cage, 300, 0.05, 12);
  auto t = std::make_shared<BindTable>(test::bind_cage(cage, skin));
  const Deformer d(t, test::surface_of(*t));
  std::mt19937 rng(8);
  double R[3][3], tr[3];
  test::random_rigid(rng, R, tr, 2.0);
  std::vector<float> moved_cage = cage.positions, moved_skin = skin;
  test::apply_rigid(moved_cage, R, tr);
  test::apply_rigid(moved_skin, R, tr);
  std::vector<float> twice = moved_skin;
  test::apply_rigid(twice, R, tr);
  DeformInputs in;
  in.skin_positions = moved_skin;
  EXPECT_LT(test::max_distance(deform(d, moved_cage, in), twice), 1e-5 * diag_of(cage));
  in.offsets = OffsetSource::Bind;
  EXPECT_LT(test::max_distance(deform(d, moved_cage, in), moved_skin), 1e-5 * diag_of(cage));
  // With Bind offsets the input only enters the blend: half strength is halfway to the input.
  in.strength = 0.5f;
  std::vector<float> shifted = skin;
  for (float& x : shifted) x += 1.0f;
  in.skin_positions = shifted;
  const auto half = deform(d, cage.positions, in);
  for (size_t i = 0; i < skin.size(); ++i)
    EXPECT_NEAR(half[i], 0.5f * (skin[i] + shifted[i]), 1e-5);
}

TEST(Deformer, UnboundVerticesPassThrough) {
  const Cage cage = test::cube();
  const std::vector<float> skin = {0.f, 0.f, 1.1f, 0.f, 0.f, 9.f};
  BindOptions o;
  o.max_distance = 1.0;
  auto t = std::make_shared<BindTable>(test::bind_cage(cage, skin, {}, o));
  const Deformer d(t, test::surface_of(*t));
  std::vector<float> moved = cage.positions;
  for (float& x : moved) x *= 2.0f;
  const auto out = deform(d, moved);
  EXPECT_EQ(out[3], skin[3]);
  EXPECT_EQ(out[4], skin[4]);
  EXPECT_EQ(out[5], skin[5]);
  EXPECT_GT(std::abs(out[2] - skin[2]), 0.5f);
}

TEST(Deformer, InPlaceDeformMatchesSeparateOutput) {
  const Cage cage = test::torus(8, 6);
  const std::vector<float> skin = test::random_points_around(cage, 500, 0.1, 9);
  auto t = std::make_shared<BindTable>(test::bind_cage(cage, skin));
  const Deformer d(t, test::surface_of(*t));
  std::vector<float> posed = cage.positions;
  for (size_t i = 2; i < posed.size(); i += 3) posed[i] += 0.3f * posed[i - 2];
  DeformInputs in;
  in.cage_positions = posed;
  in.skin_positions = skin;
  std::vector<float> out(skin.size());
  d.deform(in, out);
  std::vector<float> inplace = skin;
  in.skin_positions = inplace;
  d.deform(in, inplace);
  EXPECT_EQ(out, inplace);
}

// Bit-identical results with 1, 2 and 8 threads (each vertex is computed independently).
TEST(Deformer, OutputIsBitIdenticalAcrossThreadCounts) {
  const Cage cage = test::fan(7);
  const std::vector<float> skin = test::random_points_around(cage, 20000, 0.1, 21);
  auto t = std::make_shared<BindTable>(test::bind_cage(cage, skin));
  const Deformer d(t, test::surface_of(*t));
  std::vector<float> posed = cage.positions;
  std::mt19937 rng(2);
  std::normal_distribution<float> g(0, 0.1f);
  for (float& x : posed) x += g(rng);
  std::vector<float> tw(skin.size() / 3), rw(tw.size());
  for (size_t i = 0; i < tw.size(); ++i) tw[i] = float(i % 7) / 6, rw[i] = float(i % 5) / 4;
  DeformInputs in;
  in.translation_weights = tw;
  in.rotation_weights = rw;
  for (float x : deform_on_every_thread_count(d, posed, in)) ASSERT_TRUE(std::isfinite(x));
}

TEST(Deformer, ConcurrentDeformsOfOneDeformerMatchSerialOnes) {
  // deform() lends its per-pose buffers to the next call; calls that overlap must each get their
  // own (the contract says const and thread-safe). Two threads deform different poses, many times.
  const Cage cage = test::fan(7);
  const std::vector<float> skin = test::random_points_around(cage, 5000, 0.1, 23);
  auto t = std::make_shared<BindTable>(test::bind_cage(cage, skin));
  const Deformer d(t, test::surface_of(*t));
  std::vector<float> pose[2] = {cage.positions, cage.positions};
  for (size_t k = 0; k < pose[1].size(); k += 3)
    pose[0][k + 2] += 0.2f * pose[0][k], pose[1][k] -= 0.3f * pose[1][k + 1];
  const std::vector<float> expected[2] = {deform(d, pose[0]), deform(d, pose[1])};
  ASSERT_NE(std::memcmp(expected[0].data(), expected[1].data(), expected[0].size() * 4), 0);
  int mismatches[2] = {0, 0};
  std::thread workers[2];
  for (int w = 0; w < 2; ++w)
    workers[w] = std::thread([&, w] {
      for (int rep = 0; rep < 50; ++rep)
        if (deform(d, pose[w]) != expected[w]) ++mismatches[w];
    });
  for (std::thread& w : workers) w.join();
  EXPECT_EQ(mismatches[0], 0);
  EXPECT_EQ(mismatches[1], 0);
}

// A binding computes only its own frame type's offsets; another type's are computed on the first
// deform that reads them. They must be the very floats a binding of that type computes at build,
// also when two threads ask for them first at once.
TEST(Deformer, OffsetsOfOtherFrameTypesOnFirstUseEqualThoseOfTheirOwnBinding) {
  const Cage cage = test::fan(7);
  const std::vector<float> skin = test::random_points_around(cage, 5000, 0.1, 29);
  std::vector<float> posed = cage.positions;
  for (size_t k = 0; k < posed.size(); k += 3) posed[k + 2] += 0.3f * posed[k];
  const FrameType types[3] = {FrameType::Poly, FrameType::Limit, FrameType::PolyTranslation};
  DeformInputs from_bind;  // the precomputed offsets are those from the bind-time skin
  from_bind.offsets = OffsetSource::Bind;
  std::vector<float> own[3];  // each type deformed by a binding of that type
  for (int k = 0; k < 3; ++k) {
    BindOptions o;
    o.default_weights = frame_type_weights(types[k]);
    auto t = std::make_shared<BindTable>(test::bind_cage(cage, skin, {}, o));
    own[k] = deform(Deformer(t, test::surface_of(*t)), posed, from_bind);
  }
  BindOptions o;
  o.default_weights = frame_type_weights(FrameType::PolyTranslation);
  auto t = std::make_shared<BindTable>(test::bind_cage(cage, skin, {}, o));
  const Deformer d(t, test::surface_of(*t));
  std::vector<float> got[2];
  std::thread workers[2];
  for (int w = 0; w < 2; ++w)
    workers[w] = std::thread([&, w] {
      DeformInputs in = from_bind;
      const FrameWeights fw = frame_type_weights(types[w]);
      in.uniform_translation_weight = fw.translation;
      in.uniform_rotation_weight = fw.rotation;
      got[w] = deform(d, posed, in);
    });
  for (std::thread& w : workers) w.join();
  for (int w = 0; w < 2; ++w)
    EXPECT_EQ(got[w], own[w]) << frame_type_name(types[w]) << " deformed by a "
                              << "POLY_TRANSLATION binding differs from its own binding's";
  EXPECT_EQ(deform(d, posed, from_bind), own[2]);
  EXPECT_NE(own[0], own[1]);
  EXPECT_GT(test::max_distance(own[0], own[1]), 1e-3);
}

TEST(Deformer, CollapsedCageGivesFiniteOutput) {
  const Cage cage = test::cube();
  const std::vector<float> skin = test::random_points_around(cage, 200, 0.1, 4);
  auto t = std::make_shared<BindTable>(test::bind_cage(cage, skin));
  const Deformer d(t, test::surface_of(*t));
  const std::vector<float> collapsed(cage.positions.size(), 0.25f);  // every vertex in one point
  for (float x : deform(d, collapsed)) ASSERT_TRUE(std::isfinite(x));
}

using test::expect_error;

class DeformerBadInput : public ::testing::Test {
 protected:
  void SetUp() override {
    cage = test::cube();
    skin = test::random_points_around(cage, 20, 0.1, 8);
    table = std::make_shared<BindTable>(test::bind_cage(cage, skin));
    deformer = std::make_unique<Deformer>(table, test::surface_of(*table));
    out.assign(skin.size(), -7.f);
  }
  /// Runs deform and checks that it threw and left `out` untouched.
  void expect_rejected(DeformInputs in, ErrorCode code, const std::string& text) {
    expect_error([&] { deformer->deform(in, out); }, code, text);
    for (float x : out) ASSERT_EQ(x, -7.f) << "output written before the error";
  }
  Cage cage;
  std::vector<float> skin, out;
  std::shared_ptr<BindTable> table;
  std::unique_ptr<Deformer> deformer;
};

TEST_F(DeformerBadInput, CageVertexCountChanged) {
  std::vector<float> more = cage.positions;
  more.insert(more.end(), {0, 0, 0});
  DeformInputs in;
  in.cage_positions = more;
  expect_rejected(in, ErrorCode::TopologyMismatch, "affector vertices changed from 8 to 9");
}
TEST_F(DeformerBadInput, CageNaN) {
  std::vector<float> bad = cage.positions;
  bad[4] = NAN;
  DeformInputs in;
  in.cage_positions = bad;
  expect_rejected(in, ErrorCode::NonFinite, "affector vertex 1");
}
TEST_F(DeformerBadInput, SkinVertexCountChanged) {
  std::vector<float> fewer(skin.begin(), skin.end() - 3);
  DeformInputs in;
  in.cage_positions = cage.positions;
  in.skin_positions = fewer;
  expect_rejected(in, ErrorCode::SizeMismatch, "skin vertices changed from 20 to 19");
}
TEST_F(DeformerBadInput, SkinNaN) {
  std::vector<float> bad = skin;
  bad[30] = INFINITY;
  DeformInputs in;
  in.cage_positions = cage.positions;
  in.skin_positions = bad;
  expect_rejected(in, ErrorCode::NonFinite, "skin vertex 10");
}
// With offsets from the bind-time skin at full strength the input is not read for bound
// vertices (Surface Deform semantics): a bad input there cannot reach the output, which stays
// finite; an unbound vertex passes its input through, so a bad one there is rejected.
TEST(Deformer, InputIsValidatedWhereItIsRead) {
  const Cage cage = test::cube();
  const std::vector<float> skin = {0.f, 0.f, 1.1f, 0.f, 0.f, 9.f};
  BindOptions o;
  o.max_distance = 1.0;
  auto t = std::make_shared<BindTable>(test::bind_cage(cage, skin, {}, o));
  const Deformer d(t, test::surface_of(*t));
  DeformInputs in;
  in.cage_positions = cage.positions;
  in.offsets = OffsetSource::Bind;
  std::vector<float> input = skin, out(6, -7.f);
  input[0] = NAN;  // bound vertex 0
  in.skin_positions = input;
  d.deform(in, out);
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(out[c], skin[c], 1e-5f);
  EXPECT_EQ(out[5], 9.f);
  in.strength = 0.5f;  // now the input is blended in: rejected
  expect_error([&] { d.deform(in, out); }, ErrorCode::NonFinite, "skin vertex 0");
  in.strength = 0.0f;  // the identity copies the input: rejected too
  expect_error([&] { d.deform(in, out); }, ErrorCode::NonFinite, "skin vertex 0");
  input[0] = skin[0];
  in.skin_positions = input;
  d.deform(in, out);
  EXPECT_EQ(out, skin);  // strength 0 is the identity
  in.strength = 1.0f;
  input = skin;
  input[4] = INFINITY;  // unbound vertex 1
  in.skin_positions = input;
  out.assign(6, -7.f);
  expect_error([&] { d.deform(in, out); }, ErrorCode::NonFinite, "skin vertex 1");
  EXPECT_EQ(out, std::vector<float>(6, -7.f));
}

// The bind's own limit surface, handed to the Deformer, gives the same result as one built anew;
// a surface of another cage or other options is refused.
TEST(Deformer, SharesTheBindsLimitSurface) {
  const Cage cage = test::creased_cube();
  const std::vector<float> skin = test::random_points_around(cage, 300, 0.1, 4);
  std::shared_ptr<const LimitSurface> surface = LimitSurface::create(cage.topology);
  BindInputs in;
  in.cage_positions = cage.positions;
  auto table = std::make_shared<BindTable>(ptf::bind(*surface, skin, in));
  ASSERT_NE(surface, nullptr);
  std::vector<float> posed = cage.positions;
  for (size_t k = 0; k < posed.size(); k += 3) posed[k + 1] += 0.1f * posed[k];
  std::vector<float> via_shared;
  {
    const Deformer shared(table, surface);
    via_shared = deform(shared, posed);
  }
  // With the bind's surface gone, the next Deformer gets a new one (a cache shares live surfaces
  // only), and deforms identically.
  std::weak_ptr<const LimitSurface> bind_surface = surface;
  surface.reset();
  ASSERT_TRUE(bind_surface.expired());
  const Deformer fresh(table, test::surface_of(*table));
  EXPECT_EQ(deform(fresh, posed), via_shared);
  expect_error([&] { Deformer(table, LimitSurface::create(test::cube().topology)); },
               ErrorCode::TopologyMismatch, "affector creases changed");
  LimitSurfaceOptions o;
  o.smooth_level = 4;
  expect_error([&] { Deformer(table, LimitSurface::create(cage.topology, o)); },
               ErrorCode::TopologyMismatch, "other options");
  expect_error([&] { Deformer(table, nullptr); }, ErrorCode::EmptyMesh, "no limit surface");
}

TEST_F(DeformerBadInput, WeightsWrongLengthOrRange) {
  std::vector<float> short_w(19, 0.5f), bad_w(20, 0.5f);
  bad_w[3] = -0.1f;
  DeformInputs in;
  in.cage_positions = cage.positions;
  in.translation_weights = short_w;
  expect_rejected(in, ErrorCode::SizeMismatch, "19 translation weights for 20 skin vertices");
  in.translation_weights = {};
  in.rotation_weights = bad_w;
  expect_rejected(in, ErrorCode::OutOfRange, "rotation weight of skin vertex 3 is outside [0, 1]");
  in.rotation_weights = {};
  in.strength = 1.5f;
  expect_rejected(in, ErrorCode::OutOfRange, "strength");
}
TEST_F(DeformerBadInput, TopologyChangeIsNamed) {
  Cage other = cage;
  std::swap(other.topology.face_vertices[0], other.topology.face_vertices[1]);
  expect_error([&] { check_same_topology(table->rest_cage().topology, other.topology); },
               ErrorCode::TopologyMismatch, "affector face 0 changed");
  other = cage;
  other.topology.face_sizes.push_back(3);
  other.topology.face_vertices.insert(other.topology.face_vertices.end(), {0, 1, 2});
  expect_error([&] { check_same_topology(table->rest_cage().topology, other.topology); },
               ErrorCode::TopologyMismatch, "affector faces changed from 6 to 7");
  other = cage;
  other.topology.edge_sharpness.push_back({0, 1, 2.f});
  expect_error([&] { check_same_topology(table->rest_cage().topology, other.topology); },
               ErrorCode::TopologyMismatch, "creases changed");
}

// Points near a high-valence pole are refined level by level every pose (their stencils over the
// cage are longer than their masks): a skin dense around the poles of a 32-segment UV sphere puts
// its deep patches' points there. LIMIT frames must still sit on the posed limit surface, within
// 1e-5 of the bounding-box diagonal (float rounding), as everywhere else.
TEST(Deformer, PointsRefinedPerPoseFollowThePosedLimitSurface) {
  const Cage cage = test::uv_sphere(32, 6);
  auto s = LimitSurface::create(cage.topology);
  std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
  s->compute_control_points(cage.positions.data(), cp.data());
  std::vector<float> skin;
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> corner(0.0, 0.125), any(0.0, 1.0);
  for (int f = 0; f < cage.topology.face_count(); ++f) {
    const int first = s->first_ptex_of_face(f);
    const bool triangle = cage.topology.face_sizes[static_cast<size_t>(f)] == 3;
    for (int k = 0; k < 60; ++k) {
      // A triangle's sub-quad 0 has the pole at (0, 0); quads get a few points anywhere.
      if (!triangle && k >= 4) break;
      const double u = triangle ? corner(rng) : any(rng), v = triangle ? corner(rng) : any(rng);
      append_limit_point(*s, cp, {first, u, v}, skin);
    }
  }
  auto t = bind_with_limit_frames(cage, skin);
  const Deformer d(t, test::surface_of(*t));
  ASSERT_GT(d.stats().refined_points, 0u) << "no point refined per pose: the test misses the path";
  EXPECT_LT(test::max_distance(deform(d, cage.positions), skin), kRestTolerance * diag_of(cage));
  const std::vector<float> posed = jittered(cage.positions, rng, 0.1f);
  const auto out = deform(d, posed);
  EXPECT_LT(off_posed_limit(*s, posed, *t, out), 1e-5 * diag_of(cage));
}

/// Skin vertices on the limit surface of a UV sphere cage: at the poles and the triangles'
/// centres, a few each in the patches of depths 3 to 8 around them, one in every quad face.
std::vector<float> pole_and_centre_skin(const Cage& cage, const LimitSurface& s,
                                        const std::vector<double>& cp) {
  std::vector<float> skin;
  for (int f = 0; f < cage.topology.face_count(); ++f) {
    const int first = s.first_ptex_of_face(f);
    if (cage.topology.face_sizes[static_cast<size_t>(f)] != 3) {
      append_limit_point(s, cp, {first, 0.3, 0.6}, skin);
      continue;
    }
    // Sub-quad 0 of a pole triangle has the pole at (0, 0); every sub-quad has the triangle's
    // centre at (1, 1). Depths 3 to 8 around both.
    for (int k = 0; k < 3; ++k) {
      append_limit_point(s, cp, {first + k, 1.0, 1.0}, skin);
      append_limit_point(s, cp, {first + k, 1.0 - 0.3 / (8 << k), 1.0 - 0.7 / (8 << k)}, skin);
    }
    append_limit_point(s, cp, {first, 0.0, 0.0}, skin);
    for (int d = 3; d <= 8; ++d)
      append_limit_point(s, cp, {first, 0.6 / (1 << d), 0.2 / (1 << d)}, skin);
  }
  return skin;
}

/// Appends `count` limit points in one depth-3 patch beside the pole of the cage's first pole
/// triangle (sub-quad 0 has the pole at (0, 0); the depth-2 exact patch there is [0, 1/2]^2).
void append_pole_cluster(const LimitSurface& s, const std::vector<double>& cp, int first_triangle,
                         int count, std::vector<float>& skin) {
  for (int k = 0; k < count; ++k)
    append_limit_point(s, cp,
                       {s.first_ptex_of_face(first_triangle), 0.27 + 0.2 * (k % 4) / 4,
                        0.02 + 0.2 * (k / 4) / double((count + 3) / 4)},
                       skin);
}

int first_triangle(const Cage& cage) {
  for (int f = 0; f < cage.topology.face_count(); ++f)
    if (cage.topology.face_sizes[static_cast<size_t>(f)] == 3) return f;
  return -1;
}

// A skin dense beside a vertex of valence above 16 (a 32-segment UV sphere: valence-32 poles) is
// deformed from the surface's deeper copy (depth 6, DeformerStats::surface_depth), which evaluates
// its sparse deep patches from the exact patch of their depth-2 ancestor
// (DeformerStats::rooted_patches): skin vertices exactly at the poles and the triangles' centres,
// a few each in deep patches around them, and a cluster of 12 in one patch beside a pole (what
// makes the skin dense there). They sit on the posed limit surface as LimitSurface::evaluate gives
// it from the depth-2 surface (1e-5 of the diagonal: float rounding), give back the rest pose,
// move rigidly with the cage, and deform bit-identically on 1, 2 and 8 threads.
TEST(Deformer, SparseDeepPatchesFromTheirRootsFollowThePosedLimitSurface) {
  const Cage cage = test::uv_sphere(32, 6);
  auto s = LimitSurface::create(cage.topology);
  std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
  s->compute_control_points(cage.positions.data(), cp.data());
  std::vector<float> skin = pole_and_centre_skin(cage, *s, cp);
  append_pole_cluster(*s, cp, first_triangle(cage), 12, skin);
  auto t = bind_with_limit_frames(cage, skin);
  const Deformer d(t, test::surface_of(*t));
  ASSERT_EQ(d.stats().surface_depth, 6) << "the deeper copy is not read: the test misses the path";
  ASSERT_GT(d.stats().rooted_patches, 100u) << "no patch rooted: the test misses the path";
  EXPECT_LT(test::max_distance(deform(d, cage.positions), skin), kRestTolerance * diag_of(cage));
  std::mt19937 rng(12);
  const std::vector<float> posed = jittered(cage.positions, rng, 0.1f);
  EXPECT_LT(off_posed_limit(*s, posed, *t, deform_on_every_thread_count(d, posed)),
            1e-5 * diag_of(cage));
  const double R[3][3] = {{0.36, 0.48, -0.8}, {-0.8, 0.6, 0}, {0.48, 0.64, 0.6}};
  const double T[3] = {1.5, -0.5, 2.0};
  std::vector<float> moved_cage = cage.positions, moved_skin = skin;
  test::apply_rigid(moved_cage, R, T);
  test::apply_rigid(moved_skin, R, T);
  EXPECT_LT(test::max_distance(deform(d, moved_cage), moved_skin), 1e-5 * diag_of(cage));
}

// The deeper copy is read only where it pays (Deformer, surface_for): the same skin without the
// cluster, sparse beside the poles, is deformed from the depth-2 surface it was bound to, as are
// clusters of 7 (below kRootedBelow, deformer_state.h) and 8 beside a valence-16 pole (no deeper
// copy); a cluster of 8 beside a valence-32 one takes the deeper copy. Both surfaces deform the
// vertices they share to the same positions (1e-6 of the diagonal: float rounding), on the posed
// limit surface (1e-5). A deformer on the deeper copy keeps the surface it was given alive (a
// host's LimitSurfaceCache still holds it, and with it the deeper copy, for the next deformer).
TEST(Deformer, ReadsTheDeeperSurfaceOnlyForSkinsDenseBesideHighValencePoles) {
  auto depth_of = [](const Cage& cage, int cluster, std::vector<float>* out = nullptr,
                     std::vector<float>* skin_out = nullptr,
                     const std::vector<float>* pose = nullptr) {
    auto s = LimitSurface::create(cage.topology);
    std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
    s->compute_control_points(cage.positions.data(), cp.data());
    std::vector<float> skin = pole_and_centre_skin(cage, *s, cp);
    append_pole_cluster(*s, cp, first_triangle(cage), cluster, skin);
    auto t = bind_with_limit_frames(cage, skin);
    const Deformer d(t, s);
    EXPECT_LT(test::max_distance(deform(d, cage.positions), skin), kRestTolerance * diag_of(cage));
    if (pose) {
      *out = deform(d, *pose);
      *skin_out = skin;
      EXPECT_LT(off_posed_limit(*s, *pose, *t, *out), 1e-5 * diag_of(cage));
    }
    return d.stats().surface_depth;
  };
  const Cage poles32 = test::uv_sphere(32, 6), poles16 = test::uv_sphere(16, 6);
  std::mt19937 rng(21);
  const std::vector<float> posed = jittered(poles32.positions, rng, 0.1f);
  std::vector<float> sparse_out, dense_out, sparse_skin, dense_skin;
  EXPECT_EQ(depth_of(poles32, 0, &sparse_out, &sparse_skin, &posed), 2);
  EXPECT_EQ(depth_of(poles32, 7), 2);
  EXPECT_EQ(depth_of(poles32, 8, &dense_out, &dense_skin, &posed), 6);
  EXPECT_EQ(depth_of(poles16, 8), 2);
  ASSERT_EQ(dense_out.size(), sparse_out.size() + 3 * 8);
  // A deformer on the deeper copy keeps the surface it was given alive, so a host's cache hands
  // the next deformer of the affector that surface (and its deeper copy) again.
  {
    LimitSurfaceCache cache;
    auto s = cache.get(poles32.topology);
    std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
    s->compute_control_points(poles32.positions.data(), cp.data());
    std::vector<float> skin = pole_and_centre_skin(poles32, *s, cp);
    append_pole_cluster(*s, cp, first_triangle(poles32), 8, skin);
    auto t = bind_with_limit_frames(poles32, skin);
    const Deformer d(t, std::move(s));
    ASSERT_EQ(d.stats().surface_depth, 6);
    EXPECT_EQ(cache.live_count(), 1u);
  }
  double worst = 0;
  for (size_t i = 0; i < sparse_out.size(); ++i)
    worst = std::max(worst, double(std::abs(dense_out[i] - sparse_out[i])));
  EXPECT_LT(worst, 1e-6 * diag_of(poles32));
}

// A skin of several blocks (DeformerStats::skin_blocks: patches, groups and patch points per
// block), in random order so that every block holds vertices of every patch: LIMIT positions on the
// limit surface stay on the posed limit surface (1e-5 of the diagonal against an independent
// evaluation), the rest pose gives back the input, and the output is bit-identical on 1, 2 and 8
// threads.
TEST(Deformer, SkinInBlocksFollowsThePosedLimitSurfaceOnEveryThreadCount) {
  const Cage cage = test::uv_sphere(24, 8);
  auto s = LimitSurface::create(cage.topology);
  std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
  s->compute_control_points(cage.positions.data(), cp.data());
  std::mt19937 rng(8);
  const std::vector<float> skin = random_limit_skin(*s, cp, 70000, rng);
  auto t = bind_with_limit_frames(cage, skin);
  const Deformer d(t, test::surface_of(*t));
  ASSERT_EQ(d.stats().skin_blocks, 4u) << "the test misses the blocks it is about";
  EXPECT_LT(test::max_distance(deform(d, cage.positions), skin), kRestTolerance * diag_of(cage));
  const std::vector<float> posed = jittered(cage.positions, rng, 0.1f);
  EXPECT_LT(off_posed_limit(*s, posed, *t, deform_on_every_thread_count(d, posed)),
            1e-5 * diag_of(cage));
}

// Blocks are regions of the surface, not ranges of vertex indices (find_patches): a skin made in
// strips (as an icosphere's or a Subdivision Surface's vertices come, each half of the indices
// spread over the whole surface) splits into blocks that read about the patches a skin in surface
// order does, where halves of its index range read every patch twice. Its vertices deform as the
// same vertices in surface order do (their own patches, the same kernel paths: 1e-6 of the
// diagonal, float rounding), on the posed limit surface (1e-5), and bit-identically on 1, 2 and 8
// threads.
TEST(Deformer, BlocksOfASkinMadeInStripsAreRegionsOfTheSurface) {
  const Cage cage = test::torus(32, 16);
  auto s = LimitSurface::create(cage.topology);
  std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
  s->compute_control_points(cage.positions.data(), cp.data());
  // An 8 x 8 grid of limit points per ptex face: in surface order (face by face), and in strips
  // (row j of every face, then row j + 1): 128 consecutive vertices are a strip of 16 faces.
  constexpr int kGrid = 8;
  const int nptex = s->ptex_face_count();
  std::vector<float> by_face, in_strips;
  std::vector<size_t> strip_of;  // vertex of in_strips -> vertex of by_face
  for (int p = 0; p < nptex; ++p)
    for (int j = 0; j < kGrid; ++j)
      for (int i = 0; i < kGrid; ++i)
        append_limit_point(*s, cp, {p, (i + 0.5) / kGrid, (j + 0.5) / kGrid}, by_face);
  for (int j = 0; j < kGrid; ++j)
    for (int p = 0; p < nptex; ++p)
      for (int i = 0; i < kGrid; ++i) {
        const size_t v = (static_cast<size_t>(p) * kGrid + static_cast<size_t>(j)) * kGrid +
                         static_cast<size_t>(i);
        strip_of.push_back(v);
        in_strips.insert(in_strips.end(), by_face.begin() + static_cast<std::ptrdiff_t>(3 * v),
                         by_face.begin() + static_cast<std::ptrdiff_t>(3 * v + 3));
      }
  auto ta = bind_with_limit_frames(cage, by_face);
  auto tb = bind_with_limit_frames(cage, in_strips);
  const Deformer a(ta, test::surface_of(*ta)), b(tb, test::surface_of(*tb));
  ASSERT_EQ(a.stats().skin_blocks, 2u) << "the test misses the blocks it is about";
  ASSERT_EQ(b.stats().skin_blocks, 2u);
  EXPECT_LE(double(b.stats().patches), 1.1 * double(a.stats().patches))
      << "strips in surface order: " << a.stats().patches << " patches";
  std::mt19937 rng(3);
  const std::vector<float> posed = jittered(cage.positions, rng, 0.1f);
  const std::vector<float> out_a = deform(a, posed);
  const std::vector<float> out_b = deform_on_every_thread_count(b, posed);
  double worst = 0;
  for (size_t k = 0; k < strip_of.size(); ++k)
    for (size_t c = 0; c < 3; ++c)
      worst = std::max(worst, double(std::abs(out_b[3 * k + c] - out_a[3 * strip_of[k] + c])));
  EXPECT_LT(worst, 1e-6 * diag_of(cage));
  EXPECT_LT(off_posed_limit(*s, posed, *tb, out_b), 1e-5 * diag_of(cage));
}

// Block ends balance the work, not the vertex count (find_patches): a skin whose runs of vertices
// alternate between the surface and out of reach (unbound vertices weigh nothing) still splits in
// two blocks of bound vertices, with two threads each block runs on one (the other path, shared
// groups, with eight): the same bits either way, bound vertices on the posed limit surface (1e-5 of
// the diagonal), unbound ones passed through exactly. And a skin with no bound vertex at all.
TEST(Deformer, BlocksOfASkinPartlyOutOfReachKeepEveryVertex) {
  const Cage cage = test::uv_sphere(24, 8);
  auto s = LimitSurface::create(cage.topology);
  std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
  s->compute_control_points(cage.positions.data(), cp.data());
  std::mt19937 rng(5);
  std::vector<float> skin = random_limit_skin(*s, cp, 40000, rng);
  std::vector<char> far(skin.size() / 3);
  for (size_t i = 0; i < far.size(); ++i) {
    far[i] = (i / 1000) % 3 == 0;
    if (far[i])
      for (size_t c = 3 * i; c < 3 * i + 3; ++c) skin[c] = skin[c] * 5.0f + 40.0f;
  }
  std::uniform_real_distribution<double> any(0.0, 1.0);
  // Painted weights: fractional rotations take the scalar path (deferred slots) in both ways.
  std::vector<float> tw(far.size()), rw(far.size());
  for (size_t i = 0; i < far.size(); ++i) tw[i] = float(any(rng)), rw[i] = float(any(rng));
  BindInputs painted;
  painted.translation_weights = tw;
  painted.rotation_weights = rw;
  BindOptions o;
  o.max_distance = 0.5 * diag_of(cage);
  auto t = std::make_shared<BindTable>(test::bind_cage(cage, skin, painted, o));
  const Deformer d(t, test::surface_of(*t));
  ASSERT_EQ(d.stats().skin_blocks, 2u) << "the test misses the blocks it is about";
  const size_t far_count = static_cast<size_t>(std::count(far.begin(), far.end(), 1));
  EXPECT_EQ(d.stats().bound_vertices, skin.size() / 3 - far_count);
  EXPECT_LT(test::max_distance(deform(d, cage.positions), skin), kRestTolerance * diag_of(cage));
  const std::vector<float> posed = jittered(cage.positions, rng, 0.1f);
  const std::vector<float> out1 = deform_on_every_thread_count(d, posed);
  size_t moved = 0;
  for (size_t i = 0; i < far.size(); ++i) {
    if (far[i]) {
      for (int c = 0; c < 3; ++c) EXPECT_EQ(out1[3 * i + c], skin[3 * i + c]) << i;
    } else {
      moved += out1[3 * i] != skin[3 * i] || out1[3 * i + 2] != skin[3 * i + 2];
    }
  }
  EXPECT_GT(moved, (far.size() - far_count) / 2) << "the bound vertices follow the pose";

  o.max_distance = 1e-9 * diag_of(cage);
  for (size_t i = 0; i < skin.size(); ++i) skin[i] += 1.0f;  // all off the surface
  auto none = std::make_shared<BindTable>(test::bind_cage(cage, skin, painted, o));
  const Deformer nothing(none, test::surface_of(*none));
  EXPECT_EQ(nothing.stats().bound_vertices, 0u);
  tbb::task_arena two(2);
  std::vector<float> out;
  two.execute([&] { out = deform(nothing, posed); });
  EXPECT_EQ(out, skin);
}

}  // namespace
}  // namespace ptf

namespace ptf {
namespace {

// The deform kernel's own limit evaluation (a specialised B-spline path for regular patches)
// against LimitSurface::evaluate (OpenSubdiv's generic basis): a skin vertex lying on the limit
// surface with LIMIT frames has a zero offset, so after posing it must sit exactly on the posed
// limit surface at its bound location. Tolerance 1e-5 of the diagonal.
TEST(Deformer, LimitFramesFollowThePosedLimitSurface) {
  for (const Cage& cage : {test::grid(5, 4), test::torus(9, 7), test::cube(), test::creased_cube(),
                           test::pentagon_pyramid()}) {
    auto s = LimitSurface::create(cage.topology);
    std::vector<double> cp(3 * static_cast<size_t>(s->control_point_count()));
    s->compute_control_points(cage.positions.data(), cp.data());
    std::vector<float> skin;
    for (int p = 0; p < s->ptex_face_count(); ++p)
      for (double u : {0.1, 0.5, 0.85})
        for (double v : {0.2, 0.6}) {
          append_limit_point(*s, cp, {p, u, v}, skin);
        }
    auto t = bind_with_limit_frames(cage, skin);
    const Deformer d(t, test::surface_of(*t));
    std::mt19937 rng(3);
    const std::vector<float> posed = jittered(cage.positions, rng, 0.15f);
    const auto out = deform(d, posed);
    EXPECT_LT(off_posed_limit(*s, posed, *t, out), 1e-5 * diag_of(cage));
  }
}

}  // namespace
}  // namespace ptf
