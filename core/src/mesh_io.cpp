// OBJ input through OpenMesh's reader with a collecting importer, which keeps the vertices as
// the file lists them. OpenMesh is given only the file's vertex records: faces are taken from the
// file's face records as they are, because OpenMesh's reader rewrites a face that repeats a vertex
// (drops the repeat, or the whole face below three distinct vertices), OpenSubdiv's non-manifold
// shapes are made of exactly such faces, and its face parser asserts (aborts the process) on
// records it cannot split into vertices. The same line scan reads OpenSubdiv's `t` tags, which
// OpenMesh does not interpret.
#include "ptframes/mesh_io.h"

#include <OpenMesh/Core/IO/IOManager.hh>
#include <OpenMesh/Core/IO/MeshIO.hh>
#include <OpenMesh/Core/IO/importer/BaseImporter.hh>
#include <OpenMesh/Core/System/omstream.hh>
#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <mutex>
#include <sstream>

#include "atomic_file.h"
#include "make_error.h"
#include "ptframes/error.h"

namespace ptf {
namespace {

using namespace OpenMesh;

/// Collects OpenMesh's vertices (it is given no face records: those come from scan_obj).
class CollectingImporter : public IO::BaseImporter {
 public:
  explicit CollectingImporter(PolyMesh& m) : mesh_(m) {}

  VertexHandle add_vertex(const Vec3f& p) override {
    mesh_.positions.insert(mesh_.positions.end(), {p[0], p[1], p[2]});
    return VertexHandle(static_cast<int>(mesh_.vertex_count()) - 1);
  }
  VertexHandle add_vertex(const Vec3d& p) override {
    return add_vertex(Vec3f(float(p[0]), float(p[1]), float(p[2])));
  }
  VertexHandle add_vertex() override { return add_vertex(Vec3f(0, 0, 0)); }
  FaceHandle add_face(const VHandles&) override { return FaceHandle(static_cast<int>(faces_++)); }
  size_t n_vertices() const override { return mesh_.vertex_count(); }
  size_t n_faces() const override { return faces_; }
  size_t n_edges() const override { return 0; }

  // Everything else the reader may report (normals, UVs, colours, materials) is ignored.
  HalfedgeHandle add_edge(VertexHandle, VertexHandle) override { return HalfedgeHandle(); }
  FaceHandle add_face(HalfedgeHandle) override { return FaceHandle(); }
  void add_face_texcoords(FaceHandle, VertexHandle, const std::vector<Vec2f>&) override {}
  void add_face_texcoords(FaceHandle, VertexHandle, const std::vector<Vec3f>&) override {}
  void set_face_texindex(FaceHandle, int) override {}
  void set_point(VertexHandle, const Vec3f&) override {}
  void set_halfedge(VertexHandle, HalfedgeHandle) override {}
  void set_normal(VertexHandle, const Vec3f&) override {}
  void set_normal(VertexHandle, const Vec3d&) override {}
  void set_color(VertexHandle, const Vec3uc&) override {}
  void set_color(VertexHandle, const Vec4uc&) override {}
  void set_color(VertexHandle, const Vec3f&) override {}
  void set_color(VertexHandle, const Vec4f&) override {}
  void set_texcoord(VertexHandle, const Vec2f&) override {}
  void set_status(VertexHandle, const Attributes::StatusInfo&) override {}
  void set_next(HalfedgeHandle, HalfedgeHandle) override {}
  void set_face(HalfedgeHandle, FaceHandle) override {}
  void request_face_texcoords2D() override {}
  void set_texcoord(HalfedgeHandle, const Vec2f&) override {}
  void set_texcoord(VertexHandle, const Vec3f&) override {}
  void set_texcoord(HalfedgeHandle, const Vec3f&) override {}
  void set_status(HalfedgeHandle, const Attributes::StatusInfo&) override {}
  void set_color(EdgeHandle, const Vec3uc&) override {}
  void set_color(EdgeHandle, const Vec4uc&) override {}
  void set_color(EdgeHandle, const Vec3f&) override {}
  void set_color(EdgeHandle, const Vec4f&) override {}
  void set_status(EdgeHandle, const Attributes::StatusInfo&) override {}
  void set_normal(FaceHandle, const Vec3f&) override {}
  void set_normal(FaceHandle, const Vec3d&) override {}
  void set_color(FaceHandle, const Vec3uc&) override {}
  void set_color(FaceHandle, const Vec4uc&) override {}
  void set_color(FaceHandle, const Vec3f&) override {}
  void set_color(FaceHandle, const Vec4f&) override {}
  void set_status(FaceHandle, const Attributes::StatusInfo&) override {}
  void add_texture_information(int, std::string) override {}

 private:
  PolyMesh& mesh_;
  size_t faces_ = 0;
};

std::mutex g_reader_mutex;  // OpenMesh's IOManager and error streams are process-wide

/// Lines of an OBJ that OpenMesh's reader does not interpret for us: face-record line numbers and
/// OpenSubdiv's `t` tags.
struct ObjSideInfo {
  std::vector<size_t> face_lines;
  std::vector<int> face_sizes;     ///< corners of each face record
  std::vector<int> face_vertices;  ///< their vertex indices (0-based, relative ones resolved)
  size_t vertex_records = 0;       ///< `v` records
  std::string vertex_text;         ///< the `v` records, one per line: all OpenMesh reads
  size_t bad_index_line = 0;  ///< first face record with an index 0 or before vertex 1, 0: none
  size_t malformed_face_line = 0;  ///< first face record with a corner that has no vertex, 0: none
  std::string malformed_token;
  std::vector<std::pair<size_t, std::string>> tags;  // line number, text after "t "
};

ObjSideInfo scan_obj(const std::string& path) {
  std::ifstream is(path);
  if (!is) throw make_error(ErrorCode::Io, "cannot open '", path, "'");
  ObjSideInfo info;
  std::string line;
  size_t no = 0;
  while (std::getline(is, line)) {
    ++no;
    // Records are recognised as OpenMesh's reader does: trim " \t\r\n", skip empty lines,
    // comments and lines starting with other whitespace, then the keyword is the first token.
    const size_t first = line.find_first_not_of(" \t\r\n");
    if (first == std::string::npos || line[first] == '#') continue;
    const size_t last = line.find_last_not_of(" \t\r\n");
    const std::string record = line.substr(first, last - first + 1);
    if (std::isspace(static_cast<unsigned char>(record[0]))) continue;
    std::istringstream tokens(record);
    std::string keyword;
    tokens >> keyword;
    if (keyword == "v") {
      ++info.vertex_records;
      info.vertex_text.append(record).push_back('\n');
    } else if (keyword == "f") {
      info.face_lines.push_back(no);
      // A corner is "v", "v/vt", "v/vt/vn" or "v//vn"; v counts from 1, or back from the last
      // vertex read when negative; a corner without a vertex index ("/1/2") is refused.
      std::string tok;
      int corners = 0;
      while (info.malformed_face_line == 0 && tokens >> tok) {
        const size_t k = tok[0] == '-' ? 1 : 0;
        if (k >= tok.size() || !std::isdigit(static_cast<unsigned char>(tok[k]))) {
          info.malformed_face_line = no;
          info.malformed_token = tok;
          break;
        }
        errno = 0;
        const long index = std::strtol(tok.c_str(), nullptr, 10);
        const long resolved =
            index < 0 ? static_cast<long>(info.vertex_records) + index : index - 1;
        if (errno == ERANGE || index == 0 || resolved < 0 ||
            resolved > std::numeric_limits<int>::max()) {
          if (info.bad_index_line == 0) info.bad_index_line = no;
          break;
        }
        info.face_vertices.push_back(static_cast<int>(resolved));
        ++corners;
      }
      info.face_sizes.push_back(corners);
    } else if (keyword == "t") {
      std::string rest;
      std::getline(tokens, rest);
      info.tags.emplace_back(no, rest);
    }
  }
  if (is.bad()) throw make_error(ErrorCode::Io, "cannot read '", path, "'");
  return info;
}

}  // namespace

static PolyMesh read_obj_with(const std::string& path, const ObjSideInfo& info) {
  if (info.malformed_face_line != 0)
    throw make_error(ErrorCode::Parse, path, ":", info.malformed_face_line, ": face corner '",
                     info.malformed_token, "' does not start with a vertex index");
  PolyMesh mesh;
  CollectingImporter importer(mesh);
  IO::Options opt;
  bool ok;
  try {
    std::istringstream vertices(info.vertex_text);
    std::lock_guard<std::mutex> lock(g_reader_mutex);
    ok = IO::IOManager().read(vertices, ".obj", importer, opt);
  } catch (const std::bad_alloc&) {
    throw;
  } catch (const std::exception& e) {  // the reader's own failures become ours
    throw make_error(ErrorCode::Parse, "'", path, "' could not be read: ", e.what());
  }
  if (!ok && mesh.vertex_count() == 0)
    throw make_error(ErrorCode::Parse, "'", path,
                     "' is not a readable OBJ file or has no vertices");
  if (info.bad_index_line != 0)
    throw make_error(ErrorCode::Parse, "'", path, "':", info.bad_index_line,
                     " has a face with a vertex index out of range");
  if (mesh.vertex_count() != info.vertex_records)
    throw make_error(ErrorCode::Parse, "'", path, "': ", info.vertex_records,
                     " vertex records but ", mesh.vertex_count(), " vertices read");
  for (size_t f = 0; f < info.face_sizes.size(); ++f)
    if (info.face_sizes[f] < 3)
      throw make_error(ErrorCode::Parse, path, ":", info.face_lines[f], ": face has ",
                       info.face_sizes[f], " corner(s), at least 3 needed");
  mesh.face_sizes = info.face_sizes;
  mesh.face_vertices = info.face_vertices;
  for (size_t i = 0; i < mesh.face_vertices.size(); ++i)
    if (mesh.face_vertices[i] >= static_cast<int>(mesh.vertex_count()))
      throw make_error(ErrorCode::Parse, "'", path, "' has a face using vertex ",
                       mesh.face_vertices[i] + 1, " but only ", mesh.vertex_count(), " vertices");
  for (float x : mesh.positions)
    if (!std::isfinite(x))
      throw make_error(ErrorCode::NonFinite, "'", path, "' has a non-finite vertex coordinate");
  return mesh;
}

PolyMesh read_obj(const std::string& path) {
  return read_obj_with(path, scan_obj(path));
}

namespace {

/// One OpenSubdiv shape tag, "t name ints/floats/strings values...", read value by value; errors
/// name the file and line.
class ShapeTag {
 public:
  ShapeTag(const std::string& path, size_t line, const std::string& text)
      : path_(path), line_(line), ss_(text) {
    std::string counts;
    ss_ >> name >> counts;
    if (std::sscanf(counts.c_str(), "%d/%d/%d", &ni, &nf, &ns) != 3)
      throw make_error(ErrorCode::Parse, path, ":", line, ": tag '", name,
                       "' has no int/float/string counts");
    constexpr int kMaxTagValues = 1 << 20;
    if (ni < 0 || nf < 0 || ns < 0 || ni > kMaxTagValues || nf > kMaxTagValues ||
        ns > kMaxTagValues)
      throw make_error(ErrorCode::Parse, path, ":", line, ": tag '", name, "' has invalid counts '",
                       counts, "'");
  }
  Error fail(const std::string& why) const {
    return make_error(ErrorCode::Parse, path_, ":", line_, ": ", why);
  }
  std::vector<int> ints() {
    std::vector<int> v(static_cast<size_t>(ni));
    for (int& x : v)
      if (!(ss_ >> x)) throw fail(name + " tag is missing an integer");
    return v;
  }
  std::vector<float> floats() {
    std::vector<float> v(static_cast<size_t>(nf));
    for (float& x : v)
      if (!(ss_ >> x)) throw fail(name + " tag is missing a number");
    return v;
  }
  std::string one_string() {
    std::string v;
    if (ni != 0 || nf != 0 || ns != 1 || !(ss_ >> v))
      throw fail(name + " tag needs one string, e.g. 't " + name + " 0/0/1 ...'");
    return v;
  }

  std::string name;
  int ni = 0, nf = 0, ns = 0;  ///< how many ints, floats, strings it has

 private:
  const std::string& path_;
  size_t line_;
  std::istringstream ss_;
};

/// Applies one shape tag to a cage's topology. Hierarchical edits, which OpenSubdiv 3 ignores
/// too, get one warning per tag name on stderr (`warned` remembers the names).
void apply_tag(ShapeTag& tag, const std::string& path, CageTopology& t,
               std::vector<std::string>& warned) {
  const std::string& name = tag.name;
  const int ni = tag.ni, nf = tag.nf, ns = tag.ns;
  if (name == "crease") {
    if (ni % 2 != 0 || nf < 1 || ns != 0)
      throw tag.fail(
          "crease tag needs 2k vertex indices and one sharpness, e.g. 't crease 2/1/0 A B S'");
    const std::vector<int> idx = tag.ints();
    const std::vector<float> sharp = tag.floats();
    // One sharpness for a chain of edges, or one per edge.
    for (int k = 0; k + 1 < ni; k += 2)
      t.edge_sharpness.push_back(
          {idx[k], idx[k + 1], sharp[nf == 1 ? 0 : std::min(k / 2, nf - 1)]});
  } else if (name == "corner") {
    if (ni < 1 || nf < 1 || ns != 0)
      throw tag.fail("corner tag needs vertex indices and sharpness, e.g. 't corner 1/1/0 V S'");
    const std::vector<int> idx = tag.ints();
    const std::vector<float> sharp = tag.floats();
    for (int k = 0; k < ni; ++k)
      t.vertex_sharpness.push_back({idx[k], sharp[nf == 1 ? 0 : std::min(k, nf - 1)]});
  } else if (name == "hole") {
    if (ni < 1 || nf != 0 || ns != 0)
      throw tag.fail("hole tag needs face indices, e.g. 't hole 1/0/0 F'");
    const std::vector<int> idx = tag.ints();
    t.holes.insert(t.holes.end(), idx.begin(), idx.end());
  } else if (name == "interpolateboundary") {
    if (ni != 1 || nf != 0 || ns != 0)
      throw tag.fail(
          "interpolateboundary tag needs one integer, e.g. 't interpolateboundary 1/0/0 2'");
    const int rule = tag.ints()[0];
    if (rule < 0 || rule > 2)
      throw tag.fail("interpolateboundary " + std::to_string(rule) +
                     " is unknown (0 none, 1 edge and corner, 2 edge only)");
    t.boundary = rule == 0   ? BoundaryInterpolation::None
                 : rule == 1 ? BoundaryInterpolation::EdgeAndCorner
                             : BoundaryInterpolation::EdgeOnly;
  } else if (name == "creasemethod") {
    const std::string m = tag.one_string();
    if (m != "normal" && m != "chaikin")
      throw tag.fail("creasemethod '" + m + "' is unknown (normal or chaikin)");
    t.crease_method = m == "chaikin" ? CreaseMethod::Chaikin : CreaseMethod::Normal;
  } else if (name == "smoothtriangles") {
    const std::string m = tag.one_string();
    if (m != "catmark" && m != "smooth")
      throw tag.fail("smoothtriangles '" + m + "' is unknown (catmark or smooth)");
    t.triangles = m == "smooth" ? TriangleSubdivision::Smooth : TriangleSubdivision::Catmark;
  } else if (name == "facevaryinginterpolateboundary" || name == "facevaryingpropagatecorners") {
    // Face-varying data (UVs) does not move positions.
  } else if (name == "vertexedit" || name == "edgeedit" || name == "faceedit") {
    if (std::find(warned.begin(), warned.end(), name) == warned.end()) {
      std::fprintf(stderr,
                   "warning: %s: tag '%s' (a hierarchical edit) is ignored, as "
                   "OpenSubdiv 3 ignores it\n",
                   path.c_str(), name.c_str());
      warned.push_back(name);
    }
  } else {
    throw tag.fail("unsupported tag '" + name + "'");
  }
}

}  // namespace

Cage read_obj_cage(const std::string& path, const CageRules& rules) {
  const ObjSideInfo info = scan_obj(path);
  PolyMesh mesh = read_obj_with(path, info);
  Cage cage;
  CageTopology& t = cage.topology;
  t.vertex_count = static_cast<int>(mesh.vertex_count());
  t.face_sizes = std::move(mesh.face_sizes);
  t.face_vertices = std::move(mesh.face_vertices);
  cage.positions = std::move(mesh.positions);
  std::vector<std::string> warned;
  for (const auto& [line, text] : info.tags) {
    ShapeTag tag(path, line, text);
    apply_tag(tag, path, t, warned);
  }
  std::sort(t.holes.begin(), t.holes.end());
  t.holes.erase(std::unique(t.holes.begin(), t.holes.end()), t.holes.end());
  if (rules.boundary) t.boundary = *rules.boundary;
  if (rules.crease_method) t.crease_method = *rules.crease_method;
  if (rules.triangles) t.triangles = *rules.triangles;
  try {
    validate_cage(cage);
  } catch (const Error& e) {
    throw make_error(e.code(), path, ": ", e.what());
  }
  return cage;
}

void write_obj(const std::string& path, const PolyMesh& mesh) {
  detail::write_file_atomically(path, [&](std::ostream& os) {
    char buf[128];
    os << "# written by ptframes\n";
    for (size_t i = 0; i < mesh.vertex_count(); ++i) {
      std::snprintf(buf, sizeof buf, "v %.9g %.9g %.9g\n", mesh.positions[3 * i],
                    mesh.positions[3 * i + 1], mesh.positions[3 * i + 2]);
      os << buf;
    }
    size_t o = 0;
    for (int n : mesh.face_sizes) {
      os << 'f';
      for (int k = 0; k < n; ++k) os << ' ' << mesh.face_vertices[o + k] + 1;
      os << '\n';
      o += n;
    }
  });
}

std::vector<float> read_weights(const std::string& path, size_t expected_count) {
  std::ifstream is(path);
  if (!is) throw make_error(ErrorCode::Io, "cannot open weight file '", path, "'");
  std::vector<float> w;
  std::string line;
  size_t no = 0;
  while (std::getline(is, line)) {
    ++no;
    const size_t b = line.find_first_not_of(" \t\r");
    if (b == std::string::npos || line[b] == '#') continue;
    errno = 0;
    char* end = nullptr;
    const double x = std::strtod(line.c_str() + b, &end);
    const size_t rest = end ? std::string(end).find_first_not_of(" \t\r") : 0;
    if (end == line.c_str() + b || errno == ERANGE || rest != std::string::npos)
      throw make_error(ErrorCode::Parse, path, ":", no, ": '", line, "' is not a number");
    if (!(x >= 0.0 && x <= 1.0))
      throw make_error(ErrorCode::OutOfRange, path, ":", no, ": weight ", line,
                       " is outside [0, 1]");
    w.push_back(static_cast<float>(x));
  }
  if (is.bad()) throw make_error(ErrorCode::Io, "cannot read weight file '", path, "'");
  if (w.size() != expected_count)
    throw make_error(ErrorCode::SizeMismatch, path, " has ", w.size(), " weights for ",
                     expected_count, " skin vertices");
  return w;
}

}  // namespace ptf
