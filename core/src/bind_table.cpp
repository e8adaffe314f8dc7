#include "ptframes/bind_table.h"

#include <cmath>
#include <string>

#include "make_error.h"
#include "ptframes/error.h"
#include "scalar_rules.h"

namespace ptf {

BindTable::BindTable(Cage rest_cage, LimitSurfaceOptions surface, std::vector<float> rest_skin,
                     std::vector<BoundLocation> locations, std::vector<float> translation_weights,
                     std::vector<float> rotation_weights, std::vector<int> skin_face_sizes,
                     std::vector<int> skin_face_vertices)
    : rest_cage_(std::move(rest_cage)),
      surface_(surface),
      rest_skin_(std::move(rest_skin)),
      locations_(std::move(locations)),
      translation_weights_(std::move(translation_weights)),
      rotation_weights_(std::move(rotation_weights)),
      skin_face_sizes_(std::move(skin_face_sizes)),
      skin_face_vertices_(std::move(skin_face_vertices)) {
  validate(true);
}

BindTable::BindTable(const LimitSurface& surface, std::vector<float> rest_positions,
                     std::vector<float> rest_skin, std::vector<BoundLocation> locations,
                     std::vector<float> translation_weights, std::vector<float> rotation_weights,
                     std::vector<int> skin_face_sizes, std::vector<int> skin_face_vertices)
    : rest_cage_{surface.topology(), std::move(rest_positions)},
      surface_(surface.options()),
      rest_skin_(std::move(rest_skin)),
      locations_(std::move(locations)),
      translation_weights_(std::move(translation_weights)),
      rotation_weights_(std::move(rotation_weights)),
      skin_face_sizes_(std::move(skin_face_sizes)),
      skin_face_vertices_(std::move(skin_face_vertices)) {
  // A surface's topology was validated when it was created (OpenMesh connectivity: 3 ms on a
  // 10000-face cage, a tenth of binding 10k vertices to it): not again.
  validate(false);
}

void BindTable::validate(bool topology) const {
  if (topology)
    validate_cage(rest_cage_);
  else
    validate_positions(rest_cage_.topology, rest_cage_.positions.data(),
                       rest_cage_.positions.size());
  const size_t n = locations_.size();
  if (n == 0) throw Error(ErrorCode::EmptyMesh, "skin has no vertices");
  if (rest_skin_.size() != 3 * n || translation_weights_.size() != n ||
      rotation_weights_.size() != n)
    throw Error(ErrorCode::SizeMismatch, "bind table arrays disagree on the skin vertex count");
  validate_points(rest_skin_.data(), rest_skin_.size(), "skin");
  rules::check_unit_weights(translation_weights_, n, "translation weight");
  rules::check_unit_weights(rotation_weights_, n, "rotation weight");
  size_t total = 0;
  for (size_t f = 0; f < skin_face_sizes_.size(); ++f) {
    if (skin_face_sizes_[f] < 3)
      throw make_error(ErrorCode::InvalidFace, "skin face ", f, " has fewer than 3 vertices");
    total += static_cast<size_t>(skin_face_sizes_[f]);
  }
  if (total != skin_face_vertices_.size())
    throw Error(ErrorCode::InvalidFace, "skin face sizes do not match the face vertex list");
  for (int v : skin_face_vertices_)
    if (v < 0 || static_cast<size_t>(v) >= n)
      throw make_error(ErrorCode::InvalidFace, "a skin face uses vertex ", v, ", out of range [0, ",
                       n, ")");
  // The ptex face count follows from the topology: quads have one, n-gons n.
  int64_t nptex = 0;
  for (int s : rest_cage_.topology.face_sizes) nptex += s == 4 ? 1 : s;
  for (size_t i = 0; i < n; ++i) {
    const BoundLocation& l = locations_[i];
    if (l.ptex_face == -1) continue;
    if (l.ptex_face < 0 || l.ptex_face >= nptex || !(l.u >= 0.0f && l.u <= 1.0f) ||
        !(l.v >= 0.0f && l.v <= 1.0f))
      throw make_error(ErrorCode::BindDataCorrupt, "bound location of skin vertex ", i,
                       " is invalid");
  }
  if (surface_.isolation_level < 1 || surface_.isolation_level > 10 || surface_.smooth_level < 1 ||
      surface_.smooth_level > surface_.isolation_level)
    throw make_error(ErrorCode::OutOfRange, "isolation levels ", surface_.isolation_level, "/",
                     surface_.smooth_level, " are outside 1 <= smooth <= isolation <= 10");
}

size_t BindTable::unbound_count() const {
  size_t k = 0;
  for (const BoundLocation& l : locations_) k += l.ptex_face < 0;
  return k;
}

bool BindTable::operator==(const BindTable& o) const {
  auto same_locations = [&] {
    if (locations_.size() != o.locations_.size()) return false;
    for (size_t i = 0; i < locations_.size(); ++i) {
      const BoundLocation &a = locations_[i], &b = o.locations_[i];
      if (a.ptex_face != b.ptex_face || a.u != b.u || a.v != b.v) return false;
    }
    return true;
  };
  return rest_cage_.topology == o.rest_cage_.topology &&
         rest_cage_.positions == o.rest_cage_.positions && surface_ == o.surface_ &&
         rest_skin_ == o.rest_skin_ && same_locations() &&
         translation_weights_ == o.translation_weights_ &&
         rotation_weights_ == o.rotation_weights_ && skin_face_sizes_ == o.skin_face_sizes_ &&
         skin_face_vertices_ == o.skin_face_vertices_;
}

void check_same_topology(const CageTopology& bound, const CageTopology& now) {
  if (bound.vertex_count != now.vertex_count)
    throw make_error(ErrorCode::TopologyMismatch, "affector vertices changed from ",
                     bound.vertex_count, " to ", now.vertex_count);
  if (bound.face_count() != now.face_count())
    throw make_error(ErrorCode::TopologyMismatch, "affector faces changed from ",
                     bound.face_count(), " to ", now.face_count());
  size_t offset = 0;
  for (int f = 0; f < bound.face_count(); ++f) {
    const int n = bound.face_sizes[f];
    bool same = n == now.face_sizes[f] && offset + n <= now.face_vertices.size();
    for (int k = 0; same && k < n; ++k)
      same = bound.face_vertices[offset + k] == now.face_vertices[offset + k];
    if (!same) throw make_error(ErrorCode::TopologyMismatch, "affector face ", f, " changed");
    offset += n;
  }
  if (bound.edge_sharpness != now.edge_sharpness || bound.vertex_sharpness != now.vertex_sharpness)
    throw Error(ErrorCode::TopologyMismatch, "affector creases changed since bind");
  if (bound.boundary != now.boundary)
    throw Error(ErrorCode::TopologyMismatch, "affector boundary rule changed since bind");
  if (bound.crease_method != now.crease_method)
    throw Error(ErrorCode::TopologyMismatch, "affector crease method changed since bind");
  if (bound.triangles != now.triangles)
    throw Error(ErrorCode::TopologyMismatch, "affector triangle rule changed since bind");
  if (bound.holes != now.holes)
    throw Error(ErrorCode::TopologyMismatch, "affector holes changed since bind");
}

}  // namespace ptf
