// ptf — command-line front end of the ptframes core.
//
//   ptf bind   --affector CAGE.obj --mesh SKIN.obj [--frame-type T] [--translation-weights F]
//              [--rotation-weights F] [--max-distance D] [--boundary B] [--crease-method M]
//              [--triangles T] [--quiet] -o BIND.ptfb
//   ptf deform BIND.ptfb --affector POSED.obj [--mesh SKIN_INPUT.obj] [--translation-weights F]
//              [--rotation-weights F] [--strength S] -o OUT.obj
//   ptf info   BIND.ptfb
//
// Exit status 0 on success, 1 on bad input (one "error: ..." line on stderr), 2 on bad usage.
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <new>
#include <string>
#include <vector>

#include "ptframes/mesh_io.h"
#include "ptframes/ptframes.h"

namespace {

const char* kUsage =
    "usage:\n"
    "  ptf bind   --affector CAGE.obj --mesh SKIN.obj [--frame-type poly|limit|poly-translation]\n"
    "             [--translation-weights FILE] [--rotation-weights FILE] [--max-distance D]\n"
    "             [--boundary edge-only|edge-and-corner|none] [--crease-method normal|chaikin]\n"
    "             [--triangles catmark|smooth] [--quiet] -o BIND.ptfb\n"
    "  ptf deform BIND.ptfb --affector POSED_CAGE.obj [--mesh SKIN_INPUT.obj]\n"
    "             [--translation-weights FILE] [--rotation-weights FILE] [--strength S] -o "
    "OUT.obj\n"
    "  ptf info   BIND.ptfb\n";

struct UsageError : std::runtime_error {
  using std::runtime_error::runtime_error;
};

/// Parses "--name value" pairs and positionals; flags listed in `switches` take no value.
struct Args {
  std::map<std::string, std::string> named;
  std::vector<std::string> positional;
  Args(int argc, char** argv, int first, const std::vector<std::string>& valued,
       const std::vector<std::string>& switches) {
    for (int i = first; i < argc; ++i) {
      const std::string a = argv[i];
      if (a.size() > 1 && a[0] == '-') {
        bool is_switch = false, is_valued = false;
        for (const auto& s : switches) is_switch |= (a == s);
        for (const auto& s : valued) is_valued |= (a == s);
        if (is_switch) {
          named[a] = "1";
        } else if (is_valued) {
          if (i + 1 >= argc) throw UsageError("option " + a + " needs a value");
          named[a] = argv[++i];
        } else {
          throw UsageError("unknown option " + a);
        }
      } else {
        positional.push_back(a);
      }
    }
  }
  bool has(const std::string& k) const { return named.count(k) > 0; }
  std::string get(const std::string& k) const {
    auto it = named.find(k);
    if (it == named.end()) throw UsageError("missing " + k);
    return it->second;
  }
};

double parse_number(const std::string& s, const char* what) {
  char* end = nullptr;
  const double x = std::strtod(s.c_str(), &end);
  if (s.empty() || *end != '\0' || std::isnan(x))
    throw ptf::Error(ptf::ErrorCode::Parse, std::string(what) + " '" + s + "' is not a number");
  return x;
}

/// Progress on stderr, only when it is a terminal; at most 5 updates a second.
class ProgressBar {
 public:
  explicit ProgressBar(bool enabled) : enabled_(enabled && isatty(STDERR_FILENO)) {}
  bool operator()(double fraction) {
    if (!enabled_) return true;
    const auto now = std::chrono::steady_clock::now();
    if (fraction < 1.0 && now - last_ < std::chrono::milliseconds(200)) return true;
    last_ = now;
    const int width = 40, filled = static_cast<int>(std::lround(fraction * width));
    std::fprintf(stderr, "\rbinding [%.*s%*s] %3d%%", filled,
                 "########################################", width - filled, "",
                 static_cast<int>(std::lround(fraction * 100)));
    if (fraction >= 1.0) std::fprintf(stderr, "\n");
    std::fflush(stderr);
    return true;
  }

 private:
  bool enabled_;
  std::chrono::steady_clock::time_point last_{};
};

ptf::BoundaryInterpolation parse_boundary(const std::string& s) {
  if (s == "edge-only") return ptf::BoundaryInterpolation::EdgeOnly;
  if (s == "edge-and-corner") return ptf::BoundaryInterpolation::EdgeAndCorner;
  if (s == "none") return ptf::BoundaryInterpolation::None;
  throw ptf::Error(ptf::ErrorCode::Parse, "unknown boundary rule '" + s +
                                              "' (expected edge-only, edge-and-corner or none)");
}
const char* boundary_name(ptf::BoundaryInterpolation b) {
  return b == ptf::BoundaryInterpolation::EdgeOnly        ? "edge-only"
         : b == ptf::BoundaryInterpolation::EdgeAndCorner ? "edge-and-corner"
                                                          : "none";
}

/// The subdivision rules given on the command line (they override the cage file's tags).
ptf::CageRules parse_rules(const Args& a) {
  ptf::CageRules r;
  if (a.has("--boundary")) r.boundary = parse_boundary(a.get("--boundary"));
  if (a.has("--crease-method")) {
    const std::string m = a.get("--crease-method");
    if (m != "normal" && m != "chaikin")
      throw ptf::Error(ptf::ErrorCode::Parse,
                       "unknown crease method '" + m + "' (expected normal or chaikin)");
    r.crease_method = m == "chaikin" ? ptf::CreaseMethod::Chaikin : ptf::CreaseMethod::Normal;
  }
  if (a.has("--triangles")) {
    const std::string m = a.get("--triangles");
    if (m != "catmark" && m != "smooth")
      throw ptf::Error(ptf::ErrorCode::Parse,
                       "unknown triangle rule '" + m + "' (expected catmark or smooth)");
    r.triangles =
        m == "smooth" ? ptf::TriangleSubdivision::Smooth : ptf::TriangleSubdivision::Catmark;
  }
  return r;
}

int cmd_bind(int argc, char** argv) {
  Args a(argc, argv, 2,
         {"--affector", "--mesh", "--frame-type", "--translation-weights", "--rotation-weights",
          "--max-distance", "--boundary", "--crease-method", "--triangles", "-o", "--output"},
         {"--quiet"});
  if (!a.positional.empty()) throw UsageError("unexpected argument " + a.positional[0]);
  const std::string out = a.has("-o") ? a.get("-o") : a.get("--output");
  const ptf::Cage cage = ptf::read_obj_cage(a.get("--affector"), parse_rules(a));
  const ptf::PolyMesh skin = ptf::read_obj(a.get("--mesh"));
  ptf::BindOptions opt;
  ptf::BindInputs in;
  in.cage_positions = cage.positions;
  if (a.has("--frame-type"))
    opt.default_weights =
        ptf::frame_type_weights(ptf::parse_frame_type(a.get("--frame-type").c_str()));
  std::vector<float> tw, rw;
  if (a.has("--translation-weights"))
    tw = ptf::read_weights(a.get("--translation-weights"), skin.vertex_count());
  if (a.has("--rotation-weights"))
    rw = ptf::read_weights(a.get("--rotation-weights"), skin.vertex_count());
  in.translation_weights = tw;
  in.rotation_weights = rw;
  if (a.has("--max-distance"))
    opt.max_distance = parse_number(a.get("--max-distance"), "max distance");
  in.skin_face_sizes = skin.face_sizes;
  in.skin_face_vertices = skin.face_vertices;
  ProgressBar bar(!a.has("--quiet"));
  in.progress = [&](double f) { return bar(f); };
  const auto surface = ptf::LimitSurface::create(cage.topology);
  const ptf::BindTable table = ptf::bind(*surface, skin.positions, in, opt);
  ptf::save_bind_table(table, out);
  return 0;
}

int cmd_deform(int argc, char** argv) {
  Args a(argc, argv, 2,
         {"--affector", "--mesh", "--translation-weights", "--rotation-weights", "--strength", "-o",
          "--output"},
         {});
  if (a.positional.size() != 1) throw UsageError("deform takes one bind file");
  const std::string out = a.has("-o") ? a.get("-o") : a.get("--output");
  auto table = std::make_shared<const ptf::BindTable>(ptf::load_bind_table(a.positional[0]));
  // The posed cage is read with the rules the binding used (its file may omit the tags).
  const ptf::CageTopology& bound = table->rest_cage().topology;
  ptf::CageRules rules;
  rules.boundary = bound.boundary;
  rules.crease_method = bound.crease_method;
  rules.triangles = bound.triangles;
  ptf::Cage posed = ptf::read_obj_cage(a.get("--affector"), rules);
  // A posed cage written by another tool usually carries no tags at all: it takes the bound holes;
  // one that names holes must name the bound ones (check_same_topology says which changed).
  if (posed.topology.holes.empty()) posed.topology.holes = bound.holes;
  ptf::check_same_topology(table->rest_cage().topology, posed.topology);
  ptf::PolyMesh skin;
  if (a.has("--mesh")) {
    skin = ptf::read_obj(a.get("--mesh"));
    if (skin.vertex_count() != table->skin_vertex_count())
      throw ptf::Error(ptf::ErrorCode::SizeMismatch,
                       "skin vertices changed from " + std::to_string(table->skin_vertex_count()) +
                           " to " + std::to_string(skin.vertex_count()));
  } else {
    skin.positions = table->rest_skin();
    skin.face_sizes = table->skin_face_sizes();
    skin.face_vertices = table->skin_face_vertices();
  }
  std::vector<float> tw, rw;
  const size_t n = table->skin_vertex_count();
  if (a.has("--translation-weights")) tw = ptf::read_weights(a.get("--translation-weights"), n);
  if (a.has("--rotation-weights")) rw = ptf::read_weights(a.get("--rotation-weights"), n);
  ptf::DeformInputs in;
  in.cage_positions = posed.positions;
  in.skin_positions = skin.positions;
  in.translation_weights = tw;
  in.rotation_weights = rw;
  if (a.has("--strength")) in.strength = float(parse_number(a.get("--strength"), "strength"));
  const ptf::Deformer deformer(table, ptf::LimitSurface::create(bound, table->surface_options()));
  ptf::PolyMesh result = skin;
  deformer.deform(in, result.positions);
  ptf::write_obj(out, result);
  return 0;
}

int cmd_info(int argc, char** argv) {
  Args a(argc, argv, 2, {}, {});
  if (a.positional.size() != 1) throw UsageError("info takes one bind file");
  uint32_t version = 0;
  const ptf::BindTable t = ptf::load_bind_table(a.positional[0], &version);
  size_t poly = 0, limit = 0, poly_translation = 0, mixed = 0;
  for (size_t i = 0; i < t.skin_vertex_count(); ++i) {
    const float tw = t.translation_weights()[i], rw = t.rotation_weights()[i];
    if (tw == 1 && rw == 1)
      ++poly;
    else if (tw == 0 && rw == 0)
      ++limit;
    else if (tw == 1 && rw == 0)
      ++poly_translation;
    else
      ++mixed;
  }
  // How far the bind-time skin lies from the limit surface at its bound locations (what a LIMIT
  // skin sampled from another evaluation of the same surface should show as ~0).
  const ptf::Cage& cage = t.rest_cage();
  const auto surface = ptf::LimitSurface::create(cage.topology, t.surface_options());
  std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
  surface->compute_control_points(cage.positions.data(), cp.data());
  double max_d = 0, sum_d = 0;
  for (size_t i = 0; i < t.skin_vertex_count(); ++i) {
    const ptf::BoundLocation& l = t.locations()[i];
    if (l.ptex_face < 0) continue;
    ptf::SurfaceSample s;
    surface->evaluate(cp.data(), {l.ptex_face, l.u, l.v}, s);
    double d2 = 0;
    for (int k = 0; k < 3; ++k)
      d2 += (s.P[k] - t.rest_skin()[3 * i + k]) * (s.P[k] - t.rest_skin()[3 * i + k]);
    max_d = std::max(max_d, std::sqrt(d2));
    sum_d += std::sqrt(d2);
  }
  const size_t bound = t.skin_vertex_count() - t.unbound_count();
  const double diag = ptf::bounding_box_diagonal(cage.positions.data(), cage.positions.size() / 3);
  const ptf::CageTopology& c = cage.topology;
  std::printf(
      "{\n"
      "  \"format_version\": %u,\n"
      "  \"skin_vertices\": %zu,\n"
      "  \"bound_vertices\": %zu,\n"
      "  \"unbound_vertices\": %zu,\n"
      "  \"affector\": {\"vertices\": %d, \"faces\": %d, \"creases\": %zu, \"corners\": %zu, "
      "\"boundary\": \"%s\", \"crease_method\": \"%s\", \"triangles\": \"%s\", \"holes\": %zu, "
      "\"isolation_level\": %d, \"smooth_level\": %d},\n"
      "  \"frame_types\": {\"poly\": %zu, \"limit\": %zu, \"poly_translation\": %zu, \"mixed\": "
      "%zu},\n"
      "  \"distance_to_limit\": {\"max\": %.9g, \"mean\": %.9g, \"max_over_diagonal\": %.9g}\n"
      "}\n",
      version, t.skin_vertex_count(), t.skin_vertex_count() - t.unbound_count(), t.unbound_count(),
      c.vertex_count, c.face_count(), c.edge_sharpness.size(), c.vertex_sharpness.size(),
      boundary_name(c.boundary),
      c.crease_method == ptf::CreaseMethod::Chaikin ? "chaikin" : "normal",
      c.triangles == ptf::TriangleSubdivision::Smooth ? "smooth" : "catmark", c.holes.size(),
      t.surface_options().isolation_level, t.surface_options().smooth_level, poly, limit,
      poly_translation, mixed, max_d, bound ? sum_d / double(bound) : 0.0, max_d / diag);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2 || !std::strcmp(argv[1], "-h") || !std::strcmp(argv[1], "--help")) {
    std::fputs(kUsage, argc < 2 ? stderr : stdout);
    return argc < 2 ? 2 : 0;
  }
  const std::string cmd = argv[1];
  try {
    if (cmd == "bind") return cmd_bind(argc, argv);
    if (cmd == "deform") return cmd_deform(argc, argv);
    if (cmd == "info") return cmd_info(argc, argv);
    throw UsageError("unknown command '" + cmd + "'");
  } catch (const UsageError& e) {
    std::fprintf(stderr, "error: %s\n%s", e.what(), kUsage);
    return 2;
  } catch (const ptf::Error& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "error: out of memory\n");
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "error: %s\n", e.what());
    return 1;
  }
}
