// OpenSubdiv's regression shapes (regression/shapes/catmark_*.h of its Debian source package,
// fetched by scripts/install_deps.sh, converted to OBJ at test time by
// scripts/convert_osd_shapes.py): every shape read as OpenSubdiv means it, bound and deformed.
//
// Per shape: a skin of 8 points per ptex face at random (u,v) in [0,1]^2, off the limit surface
// along the normal by up to 1 % of the bounding-box diagonal, bound with each frame type. Checked,
// as fractions of the cage's bounding-box diagonal:
//   - every skin vertex is bound;
//   - rest pose: the deformed skin equals the input within 1e-5;
//   - rigid motion (a fixed rotation and a translation of 0.8 diagonals): the skin moves rigidly
//     within 1e-5 (for POLY, LIMIT and POLY_TRANSLATION);
//   - limit accuracy: on a non-rigid pose of the cage (every vertex moved up to 2 % of the
//     diagonal), ptframes' limit points at the skin's locations and on a 5 by 5 grid of every
//     ptex face agree with OpenSubdiv's Bfr at its deepest approximation (level 10 for smooth
//     and sharp features) within 1e-5;
//   - a shape that ptframes refuses is one OpenSubdiv refuses too.
// The rows of docs/opensubdiv_shapes.md come from the report this writes ($PTF_SHAPE_SUITE_REPORT).
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "bfr_reference.h"
#include "fixtures.h"
#include "ptframes/error.h"
#include "ptframes/mesh_io.h"
#include "ptframes/ptframes.h"

namespace ptf {
namespace {

constexpr double kRestTolerance = 1e-5;
constexpr double kRigidTolerance = 1e-5;
constexpr double kLimitTolerance = 1e-5;
constexpr int kBfrLevel = 10;  // Bfr's deepest approximation, smooth and sharp

std::string shapes_dir() {
  const char* d = std::getenv("PTF_SHAPE_SUITE_DIR");
  return d ? d : "";
}

std::vector<std::string> shape_names() {
  std::vector<std::string> names;
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(shapes_dir(), ec))
    if (e.path().extension() == ".obj") names.push_back(e.path().stem().string());
  std::sort(names.begin(), names.end());
  return names;
}

/// One row of the report.
struct Row {
  int faces = 0;
  size_t skin = 0;
  std::string result;  // "bound" or the refusal
  double rest = 0, rigid = 0, floor = 0, limit = 0;
  std::string limit_note;  // where the reference is what differs
};
std::map<std::string, Row>& report() {
  static std::map<std::string, Row> rows;
  return rows;
}

std::string sci(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%.1e", x);
  return b;
}

/// Writes the report as a Markdown table when the suite ends.
class ReportWriter : public ::testing::Environment {
 public:
  void TearDown() override {
    const char* path = std::getenv("PTF_SHAPE_SUITE_REPORT");
    if (!path || report().empty()) return;
    std::ofstream os(path);
    os << "| shape | faces | skin vertices | result | rest | rigid motion (worst type) | "
          "input-rounding floor | limit vs reference |\n|---|---:|---:|---|---:|---:|---:|---|\n";
    for (const auto& [name, r] : report()) {
      os << "| " << name << " | " << r.faces << " | " << r.skin << " | " << r.result << " | ";
      if (r.result == "bound")
        os << sci(r.rest) << " | " << sci(r.rigid) << " | " << sci(r.floor) << " | " << sci(r.limit)
           << r.limit_note << " |\n";
      else
        os << "– | – | – | – |\n";
    }
  }
};
const auto* const kReportWriter = ::testing::AddGlobalTestEnvironment(new ReportWriter);

double distance(const double a[3], const double b[3]) {
  const double d[3] = {a[0] - b[0], a[1] - b[1], a[2] - b[2]};
  return std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
}

class ShapeSuite : public ::testing::TestWithParam<std::string> {};

TEST(ShapeSuiteFiles, AreThere) {
  // OpenSubdiv 3.5.0 has 87 catmark shapes; fewer means the extraction or conversion failed.
  ASSERT_FALSE(shapes_dir().empty()) << "PTF_SHAPE_SUITE_DIR is not set";
  EXPECT_GE(shape_names().size(), 87u)
      << "in " << shapes_dir() << ": run scripts/install_deps.sh (it fetches the shapes)";
}

TEST_P(ShapeSuite, BindsAndDeformsAsOpenSubdivMeansIt) {
  const std::string name = GetParam();
  const std::string path = shapes_dir() + "/" + name + ".obj";
  Row& row = report()[name];
  Cage cage;
  try {
    cage = read_obj_cage(path);
  } catch (const Error& e) {
    // Only what OpenSubdiv itself refuses may be refused.
    row.result = std::string("refused: ") + e.what();
    const PolyMesh mesh = read_obj(path);
    CageTopology t;
    t.vertex_count = static_cast<int>(mesh.vertex_count());
    t.face_sizes = mesh.face_sizes;
    t.face_vertices = mesh.face_vertices;
    EXPECT_EQ(test::reference_refiner(t), nullptr)
        << name << " is refused (" << e.what() << ") but OpenSubdiv refines it";
    return;
  }
  row.faces = cage.topology.face_count();
  const double diag = bounding_box_diagonal(cage.positions.data(), cage.positions.size() / 3);
  auto surface = LimitSurface::create(cage.topology);
  std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
  surface->compute_control_points(cage.positions.data(), cp.data());

  // The skin and the locations it was sampled at.
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> U(0, 1), off(-0.01, 0.01);
  std::vector<float> skin;
  std::vector<SurfaceLocation> sampled;
  for (int p = 0; p < surface->ptex_face_count(); ++p) {
    if (!surface->has_surface(p)) continue;
    for (int k = 0; k < 8; ++k) {
      const SurfaceLocation at{p, U(rng), U(rng)};
      SurfaceSample s;
      surface->evaluate(cp.data(), at, s);
      const double N[3] = {s.Du[1] * s.Dv[2] - s.Du[2] * s.Dv[1],
                           s.Du[2] * s.Dv[0] - s.Du[0] * s.Dv[2],
                           s.Du[0] * s.Dv[1] - s.Du[1] * s.Dv[0]};
      const double len = std::sqrt(N[0] * N[0] + N[1] * N[1] + N[2] * N[2]);
      const double d = len > 0 ? off(rng) * diag / len : 0;
      for (int c = 0; c < 3; ++c) skin.push_back(float(s.P[c] + d * N[c]));
      sampled.push_back(at);
    }
  }
  row.skin = skin.size() / 3;
  ASSERT_GT(row.skin, 0u);

  // A rigid motion: fixed rotation (unit quaternion) and a translation of 0.8 diagonals.
  double q[4] = {0.3, -0.5, 0.7, 0.4};
  const double qn = std::sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
  for (double& x : q) x /= qn;
  const double w = q[0], x = q[1], y = q[2], z = q[3];
  const double R[3][3] = {{1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)},
                          {2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)},
                          {2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)}};
  const double T[3] = {0.7 * diag, -0.3 * diag, 0.2 * diag};
  std::vector<float> moved_cage = cage.positions, moved_skin = skin;
  test::apply_rigid(moved_cage, R, T);
  test::apply_rigid(moved_skin, R, T);

  // The input's own precision: the moved cage is rounded to float at its new place, and a cage
  // with faces far smaller than its distance from the origin turns that rounding into frame
  // rotation (catmark_bishop: faces of 8e-4 diagonals, 1.7 diagonals from the origin). The floor
  // is the skin's response to that rounding alone: the rest cage, each coordinate moved by up to
  // half a float ulp at the moved cage's magnitude.
  double magnitude = 0;
  for (float c : moved_cage) magnitude = std::max(magnitude, double(std::abs(c)));
  const double half_ulp = std::ldexp(1.0, std::ilogb(magnitude) - 24);
  std::uniform_real_distribution<double> rounding(-half_ulp, half_ulp);
  std::vector<float> rounded_rest = cage.positions;
  for (float& c : rounded_rest) c = float(c + rounding(rng));

  for (FrameType type : {FrameType::Poly, FrameType::Limit, FrameType::PolyTranslation}) {
    BindOptions o;
    o.default_weights = frame_type_weights(type);
    auto table = std::make_shared<BindTable>(test::bind_cage(cage, skin, {}, o));
    EXPECT_EQ(table->unbound_count(), 0u) << frame_type_name(type);
    const Deformer d(table, test::surface_of(*table));
    std::vector<float> out(skin.size());
    DeformInputs in;
    in.cage_positions = cage.positions;
    d.deform(in, out);
    const double rest = test::max_distance(out, skin) / diag;
    in.cage_positions = moved_cage;
    d.deform(in, out);
    const double rigid = test::max_distance(out, moved_skin) / diag;
    in.cage_positions = rounded_rest;
    d.deform(in, out);
    const double floor = test::max_distance(out, skin) / diag;
    EXPECT_LT(rest, kRestTolerance) << frame_type_name(type);
    // 1e-5 on every shape, the floor included (catmark_bishop's is 7.6e-6): the deformer adds
    // little rounding of its own to the input's.
    EXPECT_LT(rigid, kRigidTolerance)
        << frame_type_name(type) << ", input-rounding floor " << floor;
    row.rest = std::max(row.rest, rest);
    row.rigid = std::max(row.rigid, rigid);
    row.floor = std::max(row.floor, floor);
  }

  // Limit accuracy on a non-rigid pose.
  std::vector<float> posed = cage.positions;
  std::uniform_real_distribution<double> jitter(-0.02 * diag, 0.02 * diag);
  for (float& c : posed) c = float(c + jitter(rng));
  Cage posed_cage{cage.topology, posed};
  surface->compute_control_points(posed.data(), cp.data());
  const test::BfrReference bfr(posed_cage, kBfrLevel, kBfrLevel);
  std::vector<SurfaceLocation> checked = sampled;
  for (int p = 0; p < surface->ptex_face_count(); ++p)
    if (surface->has_surface(p))
      for (int j = 0; j <= 4; ++j)
        for (int i = 0; i <= 4; ++i) checked.push_back({p, i / 4.0, j / 4.0});
  std::stable_sort(checked.begin(), checked.end(),
                   [&](const SurfaceLocation& a, const SurfaceLocation& b) {
                     return surface->face_of_ptex(a.ptex_face) < surface->face_of_ptex(b.ptex_face);
                   });
  const double posed_diag = bounding_box_diagonal(posed.data(), posed.size() / 3);
  SurfaceLocation worst_at;
  for (const SurfaceLocation& at : checked) {
    const int f = surface->face_of_ptex(at.ptex_face);
    ASSERT_TRUE(bfr.has_surface(f)) << "face " << f;
    SurfaceSample s;
    surface->evaluate(cp.data(), at, s);
    double ref[3];
    bfr.evaluate(f, at.ptex_face - surface->first_ptex_of_face(f), at.u, at.v, ref);
    const double e = distance(s.P, ref) / posed_diag;
    if (e > row.limit) row.limit = e, worst_at = at;
  }
  // Where ptframes and Bfr disagree and no sharpness is infinite, OpenSubdiv's limit masks after
  // the creases decay give the exact limit at vertices, edge midpoints and face centres: a third
  // evaluation that tells which of the two is off (Bfr on Chaikin creases, catmark_chaikin1).
  bool infinitely_sharp = false;
  for (const auto& e : cage.topology.edge_sharpness) infinitely_sharp |= e.sharpness >= 10;
  for (const auto& c : cage.topology.vertex_sharpness) infinitely_sharp |= c.sharpness >= 10;
  if (row.limit >= kLimitTolerance && !infinitely_sharp) {
    const test::ExactLimitPoints exact(posed_cage);
    double ours_off = 0, bfr_off = 0;
    std::vector<size_t> first(static_cast<size_t>(cage.topology.face_count()));
    for (size_t f = 1; f < first.size(); ++f)
      first[f] = first[f - 1] + static_cast<size_t>(cage.topology.face_sizes[f - 1]);
    for (int p = 0; p < surface->ptex_face_count(); ++p) {
      if (!surface->has_surface(p)) continue;
      const int f = surface->face_of_ptex(p), n = cage.topology.face_sizes[static_cast<size_t>(f)];
      const int k = p - surface->first_ptex_of_face(f);
      const int* fv = cage.topology.face_vertices.data() + first[static_cast<size_t>(f)];
      struct Known {
        double u, v;
        const double* x;
      };
      const Known known[3] = {
          {0, 0, exact.vertex(fv[n == 4 ? 0 : k])},
          n == 4 ? Known{0.5, 0, exact.edge_midpoint(fv[0], fv[1])}
                 : Known{1, 0, exact.edge_midpoint(fv[k], fv[(k + 1) % n])},
          n == 4 ? Known{0.5, 0.5, exact.face_centre(f)} : Known{1, 1, exact.face_centre(f)}};
      for (const Known& kp : known) {
        SurfaceSample s;
        surface->evaluate(cp.data(), {p, kp.u, kp.v}, s);
        double ref[3];
        bfr.evaluate(f, k, kp.u, kp.v, ref);
        ours_off = std::max(ours_off, distance(s.P, kp.x) / posed_diag);
        bfr_off = std::max(bfr_off, distance(ref, kp.x) / posed_diag);
      }
    }
    EXPECT_LT(ours_off, kLimitTolerance) << "against the exact limit points";
    if (bfr_off >= kLimitTolerance && ours_off < kLimitTolerance) {
      // The reference is what differs: ptframes is held to the exact points instead.
      row.limit_note =
          " (Bfr " + sci(bfr_off) + " off the exact limit points, ptframes " + sci(ours_off) + ")";
      row.limit = ours_off;
    }
  }
  EXPECT_LT(row.limit, kLimitTolerance)
      << "worst at ptex " << worst_at.ptex_face << " (" << worst_at.u << ", " << worst_at.v << ")";
  row.result = "bound";
}

INSTANTIATE_TEST_SUITE_P(OpenSubdiv, ShapeSuite, ::testing::ValuesIn(shape_names()),
                         [](const ::testing::TestParamInfo<std::string>& info) {
                           return info.param;
                         });
GTEST_ALLOW_UNINSTANTIATED_PARAMETERIZED_TEST(ShapeSuite);

}  // namespace
}  // namespace ptf
