// The vectorised deform kernel (core/src/deform_kernel.*) against an independent double-precision
// computation of the memo's formula from the library's frame functions, the baseline kernel
// against the x86-64-v3 one, and uniform weights against filled arrays.
#include "deform_kernel.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <limits>
#include <memory>
#include <random>
#include <sstream>
#include <string>

#include "fixtures.h"
#include "ptframes/deformer.h"
#include "ptframes/error.h"
#include "ptframes/frame.h"
#include "ptframes/limit_surface.h"
#include "vec.h"

namespace ptf {
namespace {

double diag_of(const Cage& c) {
  return bounding_box_diagonal(c.positions.data(), c.positions.size() / 3);
}

/// Sets an environment variable for the lifetime of the object.
struct ScopedEnv {
  ScopedEnv(const char* name, const char* value) : name_(name) {
    if (const char* old = std::getenv(name)) old_ = old, had_ = true;
    setenv(name, value, 1);
  }
  ~ScopedEnv() { had_ ? setenv(name_, old_.c_str(), 1) : unsetenv(name_); }
  const char* name_;
  std::string old_;
  bool had_ = false;
};

// --- The reference: the formula of deformer.h in double, written independently of the kernel. ---
using M3 = double[3][3];

void quat_of(const M3& R, double q[4]) {  // unit quaternion (w,x,y,z) of a rotation matrix
  const double tr = R[0][0] + R[1][1] + R[2][2];
  if (tr > 0) {
    const double s = 2 * std::sqrt(tr + 1);
    q[0] = s / 4, q[1] = (R[2][1] - R[1][2]) / s, q[2] = (R[0][2] - R[2][0]) / s,
    q[3] = (R[1][0] - R[0][1]) / s;
  } else if (R[0][0] > R[1][1] && R[0][0] > R[2][2]) {
    const double s = 2 * std::sqrt(1 + R[0][0] - R[1][1] - R[2][2]);
    q[0] = (R[2][1] - R[1][2]) / s, q[1] = s / 4, q[2] = (R[0][1] + R[1][0]) / s,
    q[3] = (R[0][2] + R[2][0]) / s;
  } else if (R[1][1] > R[2][2]) {
    const double s = 2 * std::sqrt(1 + R[1][1] - R[0][0] - R[2][2]);
    q[0] = (R[0][2] - R[2][0]) / s, q[1] = (R[0][1] + R[1][0]) / s, q[2] = s / 4,
    q[3] = (R[1][2] + R[2][1]) / s;
  } else {
    const double s = 2 * std::sqrt(1 + R[2][2] - R[0][0] - R[1][1]);
    q[0] = (R[1][0] - R[0][1]) / s, q[1] = (R[0][2] + R[2][0]) / s, q[2] = (R[1][2] + R[2][1]) / s,
    q[3] = s / 4;
  }
}

/// The rotation taking frame a to frame b as a quaternion: conj(a) b.
void relative(const double a[4], const double b[4], double out[4]) {
  out[0] = a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3];
  const double c[3] = {a[2] * b[3] - a[3] * b[2], a[3] * b[1] - a[1] * b[3],
                       a[1] * b[2] - a[2] * b[1]};
  for (int k = 0; k < 3; ++k) out[1 + k] = a[0] * b[1 + k] - b[0] * a[1 + k] - c[k];
}

/// nlerp of the limit and cage rotations by r, along the arc the rest frames (Rl_rest, Rc_rest)
/// are blended along: the shorter one at rest, followed continuously (deformer.h); the pure
/// weights take the matrices themselves.
void mixed_rotation(const M3& Rl, const M3& Rc, double r, const M3& Rl_rest, const M3& Rc_rest,
                    M3& R) {
  if (r == 0 || r == 1) {
    const M3& pure = r == 0 ? Rl : Rc;
    for (int i = 0; i < 9; ++i) R[i / 3][i % 3] = pure[i / 3][i % 3];
    return;
  }
  double a[4], b[4], q[4], n2 = 0, ar[4], br[4], rel_rest[4], rel_now[4];
  quat_of(Rl, a);
  quat_of(Rc, b);
  quat_of(Rl_rest, ar);
  quat_of(Rc_rest, br);
  relative(ar, br, rel_rest);
  if (rel_rest[0] < 0)
    for (double& x : rel_rest) x = -x;
  relative(a, b, rel_now);
  const double sign = rel_now[0] * rel_rest[0] + rel_now[1] * rel_rest[1] +
                                  rel_now[2] * rel_rest[2] + rel_now[3] * rel_rest[3] <
                              0
                          ? -1
                          : 1;
  for (int i = 0; i < 4; ++i) n2 += (q[i] = (1 - r) * a[i] + sign * r * b[i]) * q[i];
  for (double& x : q) x /= std::sqrt(n2);
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  const double m[9] = {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
                       2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                       2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
  for (int i = 0; i < 9; ++i) R[i / 3][i % 3] = m[i];
}

struct MixedFrame {
  double R[3][3], x[3];
};

/// The pure frames of a location: limit and cage.
struct PureFrames {
  Frame limit, cage;
};

/// cp: the limit surface's control points for `cage` (compute_control_points).
PureFrames pure_frames(const LimitSurface& s, const std::vector<float>& cage,
                       const std::vector<double>& cp, const BoundLocation& l) {
  const SurfaceLocation at{l.ptex_face, l.u, l.v};
  SurfaceSample c;
  s.evaluate_cage(cage.data(), at, c);
  double corners[4][3];
  s.cage_quad_corners(cage.data(), l.ptex_face, corners);
  const double I[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  PureFrames f;
  cage_frame(c, corners, I, f.cage);
  f.limit = limit_frame_at(s, cp.data(), at, f.cage);
  return f;
}

MixedFrame mix(const PureFrames& f, const PureFrames& rest, double t, double r) {
  MixedFrame m;
  mixed_rotation(f.limit.R, f.cage.R, r, rest.limit.R, rest.cage.R, m.R);
  for (int k = 0; k < 3; ++k)
    m.x[k] = f.limit.origin[k] + t * (f.cage.origin[k] - f.limit.origin[k]);
  return m;
}

struct Weights {
  std::vector<float> t, r, influence;
};

/// Pure frame types, fractional weights and influences mixed vertex by vertex, so that groups of
/// the kernel mix lanes of every kind.
Weights mixed_weights(size_t n, unsigned seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0, 1);
  Weights w;
  for (size_t i = 0; i < n; ++i) {
    const int kind = static_cast<int>(rng() % 5);
    const FrameWeights pure = frame_type_weights(static_cast<FrameType>(kind % 3));
    w.t.push_back(kind < 3 ? pure.translation : u(rng));
    w.r.push_back(kind < 3 ? pure.rotation : (kind == 3 ? 0.0f : u(rng)));
    const int blend = static_cast<int>(rng() % 4);
    w.influence.push_back(blend == 0 ? 0.0f : blend == 1 ? u(rng) : 1.0f);
  }
  return w;
}

/// One pure frame type for every vertex with influences mixed: every group of the kernel is pure
/// (the x86-64-v4 kernel runs two groups of one patch as one pair then).
Weights pure_weights(size_t n, FrameType type, unsigned seed) {
  Weights w = mixed_weights(n, seed);
  const FrameWeights pure = frame_type_weights(type);
  w.t.assign(n, pure.translation);
  w.r.assign(n, pure.rotation);
  return w;
}

/// The kernels a test runs on this CPU: the one it picks, then each it can be capped to.
const char* const kForcedKernels[] = {nullptr, "x86-64-v3", "baseline"};

std::vector<float> posed(const Cage& c, unsigned seed) {
  std::vector<float> P = c.positions;
  std::mt19937 rng(seed);
  std::normal_distribution<float> g(0, 0.05f * float(diag_of(c)));
  for (float& x : P) x += g(rng);
  return P;
}

/// sin^2 of the angle between a sample's derivatives.
double sin2_of_derivatives(const SurfaceSample& x) {
  double n[3];
  detail::cross3(x.Du, x.Dv, n);
  return detail::dot3(n, n) / (detail::dot3(x.Du, x.Du) * detail::dot3(x.Dv, x.Dv) + 1e-300);
}

/// Where the reference's limit frame is ill-conditioned: the derivatives within about 2 degrees of
/// parallel (sin^2 below this), as on a ptex face whose parametrization folds along an infinitely
/// sharp crease. Float rounding of the derivatives turns the frame 1/sin times more there, and the
/// kernel takes the frame a little nearer the face centre by its rest rule (LimitRule in
/// deformer_state.h), which the reference does not model.
constexpr double kIllConditionedSin2 = 1e-3;

/// Largest distance between the Deformer's output and the double-precision reference, for the
/// skin bound in `table` deformed to cage pose `now` with weights `w`, strength 0.9, over the
/// vertices whose reference frame is well conditioned (kIllConditionedSin2, at rest and in the
/// pose); `ill` counts the others and `worst_ill` is their largest distance.
double worst_against_reference(const Cage& cage, const std::vector<float>& skin,
                               const std::shared_ptr<BindTable>& table, const Deformer& d,
                               const Weights& w, const std::vector<float>& now, OffsetSource source,
                               size_t& ill, double& worst_ill) {
  std::vector<float> input = skin;  // an upstream change to the skin (used by Input)
  for (size_t k = 0; k < input.size(); k += 3) input[k] += 0.01f * std::sin(float(k));
  DeformInputs in;
  in.cage_positions = now;
  in.skin_positions = input;
  in.translation_weights = w.t;
  in.rotation_weights = w.r;
  in.influence = w.influence;
  in.strength = 0.9f;
  in.offsets = source;
  std::vector<float> out(skin.size());
  d.deform(in, out);

  auto s = LimitSurface::create(cage.topology);
  std::vector<double> cp_rest(3 * static_cast<size_t>(s->control_point_count())), cp_now(cp_rest);
  s->compute_control_points(cage.positions.data(), cp_rest.data());
  s->compute_control_points(now.data(), cp_now.data());
  double worst = 0;
  ill = 0;
  worst_ill = 0;
  for (size_t i = 0; i < skin.size() / 3; ++i) {
    const BoundLocation& l = table->locations()[i];
    EXPECT_GE(l.ptex_face, 0);
    if (l.ptex_face < 0) return 1e30;
    SurfaceSample at_rest, in_pose;
    s->evaluate(cp_rest.data(), {l.ptex_face, l.u, l.v}, at_rest);
    s->evaluate(cp_now.data(), {l.ptex_face, l.u, l.v}, in_pose);
    const bool conditioned =
        std::min(sin2_of_derivatives(at_rest), sin2_of_derivatives(in_pose)) >= kIllConditionedSin2;
    ill += conditioned ? 0 : 1;
    const PureFrames rest_frames = pure_frames(*s, cage.positions, cp_rest, l);
    const MixedFrame rest = mix(rest_frames, rest_frames, w.t[i], w.r[i]);
    const MixedFrame cur = mix(pure_frames(*s, now, cp_now, l), rest_frames, w.t[i], w.r[i]);
    const float* src = source == OffsetSource::Bind ? &skin[3 * i] : &input[3 * i];
    double d_rest[3], off[3];
    for (int c = 0; c < 3; ++c) d_rest[c] = src[c] - rest.x[c];
    for (int c = 0; c < 3; ++c)
      off[c] = rest.R[0][c] * d_rest[0] + rest.R[1][c] * d_rest[1] + rest.R[2][c] * d_rest[2];
    const double blend = 0.9 * w.influence[i];
    for (int c = 0; c < 3; ++c) {
      const double v =
          cur.R[c][0] * off[0] + cur.R[c][1] * off[1] + cur.R[c][2] * off[2] + cur.x[c];
      const double want = input[3 * i + c] + blend * (v - input[3 * i + c]);
      EXPECT_TRUE(std::isfinite(out[3 * i + c]));
      double& bound = conditioned ? worst : worst_ill;
      bound = std::max(bound, std::abs(want - out[3 * i + c]));
    }
  }
  return worst;
}

// The kernel's float result against the double reference: 1e-5 of the diagonal (float rounding of
// frames and offsets; the limit evaluation is checked at the same tolerance in deformer_test).
// Every kernel this CPU runs, with weights mixed lane by lane and with each pure frame type.
// Vertices where the reference frame is ill-conditioned (kIllConditionedSin2: bound on an
// infinitely sharp crease of the creased cube, where a face's derivatives fold, or at a grid's
// boundary corners) are at most 1 % of a skin and held to 1e-2 of the diagonal (the frame of a
// point 1e-4 of the way toward the face centre, where the normal turns fast).
TEST(DeformKernel, MatchesIndependentDoublePrecisionFormula) {
  for (const char* forced : kForcedKernels) {
    std::unique_ptr<ScopedEnv> force;
    if (forced) force = std::make_unique<ScopedEnv>("PTF_KERNEL", forced);
    for (const Cage& cage :
         {test::torus(12, 8), test::grid(6, 5), test::creased_cube(), test::pentagon_pyramid()}) {
      const std::vector<float> skin = test::random_points_around(cage, 3000, 0.1, 21);
      auto table = std::make_shared<BindTable>(test::bind_cage(cage, skin));
      const Deformer d(table, test::surface_of(*table));
      const size_t n = skin.size() / 3;
      const std::pair<const char*, Weights> weights[] = {
          {"mixed", mixed_weights(n, 4)},
          {"POLY", pure_weights(n, FrameType::Poly, 5)},
          {"LIMIT", pure_weights(n, FrameType::Limit, 6)},
          {"POLY_TRANSLATION", pure_weights(n, FrameType::PolyTranslation, 7)}};
      for (const auto& [name, w] : weights)
        for (OffsetSource source : {OffsetSource::Bind, OffsetSource::Input}) {
          size_t ill = 0;
          double worst_ill = 0;
          const double worst = worst_against_reference(cage, skin, table, d, w, posed(cage, 8),
                                                       source, ill, worst_ill);
          const std::string what =
              std::to_string(cage.positions.size() / 3) + " cage vertices, " + name + " weights, " +
              (source == OffsetSource::Bind ? "bind" : "input") + ", " + d.kernel_isa();
          EXPECT_LT(worst, 1e-5 * diag_of(cage)) << what;
          EXPECT_LE(ill, n / 100) << what;
          EXPECT_LT(worst_ill, 1e-2 * diag_of(cage)) << what;
        }
    }
  }
}

// Vertices on sparsely used patches (around extraordinary vertices, along semi-sharp creases, on
// Gregory patches) are evaluated from per-vertex limit stencils over the cage: the same 1e-5 of
// the diagonal against the double reference, on cages with poles of valence 3 to 32, a
// semi-sharp crease and a boundary, with skins sparse (most vertices in stencil groups) and dense
// (fewer), both kernels.
TEST(DeformKernel, StencilGroupsMatchIndependentDoublePrecisionFormula) {
  Cage semi = test::grid(5, 4);
  semi.topology.edge_sharpness = {{7, 8, 2.5f}, {8, 9, 2.5f}};
  for (const Cage& cage : {test::cube(), test::fan(9), test::uv_sphere(32, 12),
                           test::pentagon_pyramid(), semi, test::creased_cube()})
    for (size_t count : {300, 5000})
      for (const char* forced : kForcedKernels) {
        std::unique_ptr<ScopedEnv> force;
        if (forced) force = std::make_unique<ScopedEnv>("PTF_KERNEL", forced);
        const std::vector<float> skin = test::random_points_around(cage, count, 0.05, 31);
        auto table = std::make_shared<BindTable>(test::bind_cage(cage, skin));
        const Deformer d(table, test::surface_of(*table));
        const DeformerStats st = d.stats();
        if (count == 300)
          EXPECT_GT(st.stencil_vertices, 0u)
              << cage.positions.size() / 3 << " cage vertices, " << d.kernel_isa();
        // Around the UV sphere's poles each ptex face holds a few stencil vertices: the faces
        // share groups (one per face left them 3 lanes full of 8 on average, merged 6).
        if (count == 5000 && cage.topology.face_count() == 32 * 12)
          EXPECT_GE(st.stencil_vertices, 5 * st.stencil_groups) << d.kernel_isa();
        for (OffsetSource source : {OffsetSource::Bind, OffsetSource::Input}) {
          size_t ill = 0;
          double worst_ill = 0;
          const double worst =
              worst_against_reference(cage, skin, table, d, mixed_weights(skin.size() / 3, 6),
                                      posed(cage, 9), source, ill, worst_ill);
          std::ostringstream what;
          what << cage.positions.size() / 3 << " cage vertices, " << count << " skin vertices ("
               << st.stencil_vertices << " in stencils), " << d.kernel_isa();
          EXPECT_LT(worst, 1e-5 * diag_of(cage)) << what.str();
          EXPECT_LE(ill, skin.size() / 3 / 100) << what.str();
          EXPECT_LT(worst_ill, 1e-2 * diag_of(cage)) << what.str();
        }
      }
}

// Every build of the kernel computes the same thing; they differ by FMA rounding only (1e-6 of the
// diagonal), with weights mixed and pure (the x86-64-v4 kernel's pairs). On a CPU without AVX2
// all are the baseline kernel and agree exactly.
TEST(DeformKernel, BaselineAndNativeKernelsAgree) {
  const Cage cage = test::torus(10, 6);
  const std::vector<float> skin = test::random_points_around(cage, 5000, 0.15, 2);
  auto table = std::make_shared<BindTable>(test::bind_cage(cage, skin));
  const Deformer native(table, test::surface_of(*table));
  std::unique_ptr<Deformer> v3, baseline;
  {
    const ScopedEnv force("PTF_KERNEL", "x86-64-v3");
    v3 = std::make_unique<Deformer>(table, test::surface_of(*table));
  }
  {
    const ScopedEnv force("PTF_KERNEL", "baseline");
    baseline = std::make_unique<Deformer>(table, test::surface_of(*table));
  }
  EXPECT_STREQ(baseline->kernel_isa(), "baseline");
  EXPECT_STRNE(v3->kernel_isa(), "x86-64-v4");
  const size_t n = skin.size() / 3;
  const std::vector<float> now = posed(cage, 3);
  for (const Weights& w : {mixed_weights(n, 9), pure_weights(n, FrameType::Limit, 9),
                           pure_weights(n, FrameType::PolyTranslation, 9)}) {
    DeformInputs in;
    in.cage_positions = now;
    in.translation_weights = w.t;
    in.rotation_weights = w.r;
    std::vector<float> a(skin.size()), b(skin.size()), c(skin.size());
    native.deform(in, a);
    v3->deform(in, b);
    baseline->deform(in, c);
    EXPECT_LT(test::max_distance(a, c), 1e-6 * diag_of(cage)) << native.kernel_isa();
    EXPECT_LT(test::max_distance(b, c), 1e-6 * diag_of(cage)) << v3->kernel_isa();
  }
}

// The stencil groups' accumulation (kernel::StencilRowsFn) in every build the CPU runs against
// the sums in long double: 8 rows over 200 entries that repeat rows, within (terms + 1) ulps of the
// sum of the terms' magnitudes (the bound of a sum in order; the vector builds fuse multiply-adds,
// the baseline one does not); rows no entry names stay untouched.
TEST(DeformKernel, StencilRowsMatchLongDoubleSums) {
  constexpr size_t kRow = 3 * kernel::kLanes;
  std::mt19937 rng(4);
  std::uniform_real_distribution<double> weight(-1.0, 1.0);
  std::uniform_int_distribution<int32_t> pick(0, 7);
  std::vector<double> w(kRow), we(200), start(10 * kRow);
  std::vector<int32_t> row(we.size());
  for (double& x : w) x = weight(rng);
  for (double& x : we) x = weight(rng);
  for (double& x : start) x = weight(rng);
  for (int32_t& r : row) r = pick(rng);
  std::vector<long double> exact(start.begin(), start.end()), magnitude(start.size());
  std::vector<int> terms(start.size(), 1);
  for (size_t i = 0; i < start.size(); ++i) magnitude[i] = std::abs(start[i]);
  for (size_t e = 0; e < we.size(); ++e)
    for (size_t m = 0; m < kRow; ++m) {
      const size_t i = static_cast<size_t>(row[e]) * kRow + m;
      exact[i] += static_cast<long double>(w[m]) * we[e];
      magnitude[i] += std::abs(static_cast<long double>(w[m]) * we[e]);
      ++terms[i];
    }
  for (const char* isa : {"baseline", "x86-64-v3", "native"}) {
    const ScopedEnv force("PTF_KERNEL", isa);
    const kernel::Kernel& k = kernel::kernel_for_this_cpu();
    std::vector<double> acc = start;
    k.stencil_rows(w.data(), we.data(), row.data(), static_cast<int>(we.size()), acc.data());
    for (size_t i = 0; i < acc.size(); ++i) {
      EXPECT_LE(std::abs(static_cast<long double>(acc[i]) - exact[i]),
                (terms[i] + 1) * std::numeric_limits<double>::epsilon() * magnitude[i])
          << k.isa << " element " << i;
      if (i >= 8 * kRow) EXPECT_EQ(acc[i], start[i]) << k.isa;
    }
  }
}

// Uniform weights are the same computation as arrays filled with the weight: bit for bit.
TEST(DeformKernel, UniformWeightsEqualFilledArrays) {
  const Cage cage = test::creased_cube();
  const std::vector<float> skin = test::random_points_around(cage, 2000, 0.15, 5);
  auto table = std::make_shared<BindTable>(test::bind_cage(cage, skin));
  const Deformer d(table, test::surface_of(*table));
  const std::vector<float> now = posed(cage, 6);
  for (FrameType type : {FrameType::Poly, FrameType::Limit, FrameType::PolyTranslation}) {
    const FrameWeights fw = frame_type_weights(type);
    const std::vector<float> tw(skin.size() / 3, fw.translation), rw(skin.size() / 3, fw.rotation);
    DeformInputs filled, uniform;
    filled.cage_positions = uniform.cage_positions = now;
    filled.translation_weights = tw;
    filled.rotation_weights = rw;
    uniform.uniform_translation_weight = fw.translation;
    uniform.uniform_rotation_weight = fw.rotation;
    std::vector<float> a(skin.size()), b(skin.size());
    d.deform(filled, a);
    d.deform(uniform, b);
    EXPECT_EQ(a, b) << frame_type_name(type);
  }
  DeformInputs bad;
  bad.cage_positions = now;
  bad.uniform_rotation_weight = 1.5f;
  std::vector<float> out(skin.size(), 7.0f);
  test::expect_error([&] { d.deform(bad, out); }, ErrorCode::OutOfRange,
                     "uniform rotation weight is outside [0, 1]");
  EXPECT_EQ(out, std::vector<float>(skin.size(), 7.0f));  // nothing written
}

}  // namespace
}  // namespace ptf
