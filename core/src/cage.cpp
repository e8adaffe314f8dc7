// Cage validation. OpenSubdiv accepts degenerate input silently (zero-area faces, NaN, repeated
// vertices), so everything a limit surface needs is checked here, with messages naming the culprit.
#include "ptframes/cage.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include <algorithm>
#include <cmath>
#include <string>
#include <unordered_set>

#include "make_error.h"
#include "ptframes/error.h"
#include "vec.h"

namespace ptf {
namespace {

std::string num(double x) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", x);
  return buf;
}

// OpenSubdiv's own limit on a vertex's faces and a face's vertices (Vtr::VALENCE_LIMIT): beyond
// it TopologyRefinerFactory refuses the mesh.
constexpr int kOpenSubdivValenceLimit = (1 << 16) - 1;

/// Whether face f (its n indices at `fv`) uses a vertex more than once: OpenSubdiv refines such a
/// face as non-manifold topology (a degenerate edge), as its regression shapes do.
bool has_repeated_vertex(const int* fv, int n) {
  for (int k = 1; k < n; ++k)
    for (int j = 0; j < k; ++j)
      if (fv[j] == fv[k]) return true;
  return false;
}

}  // namespace

void validate_topology(const CageTopology& t) {
  if (t.vertex_count <= 0 || t.face_sizes.empty())
    throw make_error(ErrorCode::EmptyMesh, "affector has no ",
                     t.vertex_count <= 0 ? "vertices" : "faces");
  size_t total = 0;
  for (int f = 0; f < t.face_count(); ++f) {
    if (t.face_sizes[f] < 3)
      throw make_error(ErrorCode::InvalidFace, "affector face ", f, " has ", t.face_sizes[f],
                       " vertices (at least 3 needed)");
    if (t.face_sizes[f] > kOpenSubdivValenceLimit)
      throw make_error(ErrorCode::InvalidFace, "affector face ", f, " has ", t.face_sizes[f],
                       " vertices, more than OpenSubdiv's limit of ", kOpenSubdivValenceLimit);
    total += static_cast<size_t>(t.face_sizes[f]);
  }
  if (total != t.face_vertices.size())
    throw make_error(ErrorCode::InvalidFace, "affector face sizes add up to ", total, " but ",
                     t.face_vertices.size(), " face vertex indices were given");
  size_t offset = 0;
  for (int f = 0; f < t.face_count(); ++f) {
    const int n = t.face_sizes[f];
    for (int k = 0; k < n; ++k) {
      const int v = t.face_vertices[offset + k];
      if (v < 0 || v >= t.vertex_count)
        throw make_error(ErrorCode::InvalidFace, "affector face ", f, " uses vertex ", v,
                         ", out of range [0, ", t.vertex_count, ")");
    }
    offset += n;
  }
  // Non-manifold topology (edges on three or more faces, bow-tie vertices, faces back to back or
  // with a repeated vertex, inconsistent winding) is OpenSubdiv's to refine, and it does: only
  // its own limit is checked.
  std::vector<int> faces_at(static_cast<size_t>(t.vertex_count), 0);
  for (int v : t.face_vertices)
    if (++faces_at[static_cast<size_t>(v)] > kOpenSubdivValenceLimit)
      throw make_error(ErrorCode::InvalidFace, "affector vertex ", v, " is used by more than ",
                       kOpenSubdivValenceLimit,
                       " face corners, OpenSubdiv's limit on a vertex's valence");

  // Sharpness tags must name existing edges / vertices.
  std::unordered_set<uint64_t> edges;
  offset = 0;
  auto key = [](int a, int b) {
    if (a > b) std::swap(a, b);
    return (static_cast<uint64_t>(static_cast<uint32_t>(a)) << 32) | static_cast<uint32_t>(b);
  };
  for (int f = 0; f < t.face_count(); ++f) {
    const int n = t.face_sizes[f];
    for (int k = 0; k < n; ++k)
      edges.insert(key(t.face_vertices[offset + k], t.face_vertices[offset + (k + 1) % n]));
    offset += n;
  }
  for (size_t i = 0; i < t.edge_sharpness.size(); ++i) {
    const EdgeSharpness& e = t.edge_sharpness[i];
    if (!std::isfinite(e.sharpness) || e.sharpness < 0)
      throw make_error(ErrorCode::OutOfRange, "affector crease ", i, " has sharpness ",
                       num(e.sharpness), " (must be finite and >= 0)");
    if (e.v0 < 0 || e.v1 < 0 || e.v0 >= t.vertex_count || e.v1 >= t.vertex_count ||
        !edges.count(key(e.v0, e.v1)))
      throw make_error(ErrorCode::InvalidFace, "affector crease ", i, " names edge ", e.v0, "-",
                       e.v1, ", which is not an edge of the cage");
  }
  for (size_t i = 0; i < t.vertex_sharpness.size(); ++i) {
    const VertexSharpness& c = t.vertex_sharpness[i];
    if (!std::isfinite(c.sharpness) || c.sharpness < 0)
      throw make_error(ErrorCode::OutOfRange, "affector corner ", i, " has sharpness ",
                       num(c.sharpness), " (must be finite and >= 0)");
    if (c.vertex < 0 || c.vertex >= t.vertex_count)
      throw make_error(ErrorCode::InvalidFace, "affector corner ", i, " names vertex ", c.vertex,
                       ", out of range");
  }
  for (size_t i = 0; i < t.holes.size(); ++i) {
    const int h = t.holes[i];
    if (h < 0 || h >= t.face_count())
      throw make_error(ErrorCode::InvalidFace, "affector hole ", i, " names face ", h,
                       ", out of range [0, ", t.face_count(), ")");
    if (i > 0 && h <= t.holes[i - 1])
      throw make_error(ErrorCode::InvalidFace,
                       "affector holes must be listed once each in ascending order (face ", h,
                       " after ", t.holes[i - 1], ")");
  }
  if (t.holes.size() == t.face_sizes.size())
    throw Error(ErrorCode::EmptyMesh, "every affector face is a hole: there is no surface");
  if (static_cast<int>(t.boundary) > 2 || static_cast<int>(t.crease_method) > 1 ||
      static_cast<int>(t.triangles) > 1)
    throw Error(ErrorCode::OutOfRange, "affector subdivision rule is unknown");
}

void validate_points(const float* P, size_t count, const char* what) {
  // Every deform validates the whole skin: a branch-free pass (vectorised) first, the loop that
  // names the culprit only when something is wrong. NaN fails the comparison.
  const bool all_ok = tbb::parallel_reduce(
      tbb::blocked_range<size_t>(0, count, 1 << 16), true,
      [&](const tbb::blocked_range<size_t>& r, bool ok) {
        for (size_t i = r.begin(); i < r.end(); ++i) ok &= std::abs(P[i]) <= kMaxCoordinate;
        return ok;
      },
      [](bool a, bool b) { return a && b; });
  if (all_ok) return;
  for (size_t i = 0; i < count; ++i) {
    if (!std::isfinite(P[i]))
      throw make_error(ErrorCode::NonFinite, what, " vertex ", i / 3,
                       " has a non-finite coordinate");
    if (std::abs(P[i]) > kMaxCoordinate)
      throw make_error(ErrorCode::OutOfRange, what, " vertex ", i / 3, " has a coordinate of ",
                       num(P[i]), ", beyond +-1e9");
  }
}

std::vector<int> pinched_vertices(const CageTopology& t) {
  std::vector<int> out;
  size_t offset = 0;
  for (const int n : t.face_sizes) {
    const int* fv = t.face_vertices.data() + offset;
    for (int a = 0; a < n; ++a)
      for (int b = a + 2; b < n; ++b)
        if (fv[a] == fv[b] && !(a == 0 && b == n - 1)) out.push_back(fv[a]);
    offset += static_cast<size_t>(n);
  }
  std::sort(out.begin(), out.end());
  out.erase(std::unique(out.begin(), out.end()), out.end());
  return out;
}

double bounding_box_diagonal(const float* P, size_t n) {
  if (n == 0) return 0.0;
  double lo[3] = {P[0], P[1], P[2]}, hi[3] = {P[0], P[1], P[2]};
  for (size_t i = 1; i < n; ++i)
    for (int c = 0; c < 3; ++c) {
      lo[c] = std::min(lo[c], double(P[3 * i + c]));
      hi[c] = std::max(hi[c], double(P[3 * i + c]));
    }
  const double d[3] = {hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]};
  return detail::length3(d);
}

void validate_positions(const CageTopology& t, const float* P, size_t count) {
  const size_t want = static_cast<size_t>(t.vertex_count) * 3;
  if (count != want)
    throw make_error(ErrorCode::SizeMismatch, "affector has ", t.vertex_count, " vertices but ",
                     count / 3, " positions were given");
  validate_points(P, count, "affector");
  const double diag = bounding_box_diagonal(P, static_cast<size_t>(t.vertex_count));
  if (!(diag > 0))
    throw Error(ErrorCode::DegenerateGeometry, "affector is degenerate: all vertices coincide");
  // A face is degenerate when its (Newell) area is negligible at the cage's scale.
  const double min_area = 1e-10 * diag * diag;
  size_t offset = 0;
  for (int f = 0; f < t.face_count(); ++f) {
    const int n = t.face_sizes[f];
    double N[3] = {0, 0, 0};
    for (int k = 0; k < n; ++k) {
      const float* a = P + 3 * static_cast<size_t>(t.face_vertices[offset + k]);
      const float* b = P + 3 * static_cast<size_t>(t.face_vertices[offset + (k + 1) % n]);
      N[0] += (double(a[1]) - b[1]) * (double(a[2]) + b[2]);
      N[1] += (double(a[2]) - b[2]) * (double(a[0]) + b[0]);
      N[2] += (double(a[0]) - b[0]) * (double(a[1]) + b[1]);
    }
    // A face with a repeated vertex may be degenerate by construction (OpenSubdiv's non-manifold
    // shapes collapse faces onto an edge or a point): only a face of distinct vertices that has
    // no area is a modelling error.
    if (0.5 * detail::length3(N) < min_area &&
        !has_repeated_vertex(t.face_vertices.data() + offset, n))
      throw make_error(ErrorCode::DegenerateGeometry, "affector face ", f, " has zero area");
    offset += n;
  }
}

void validate_cage(const Cage& cage) {
  validate_topology(cage.topology);
  validate_positions(cage.topology, cage.positions.data(), cage.positions.size());
}

}  // namespace ptf
