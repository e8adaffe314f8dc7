// ptframes — binding a skin to the limit surface of an affector cage.
//
// The surface is an input, as in OpenSubdiv: LimitSurface::create (limit_surface.h) builds the
// cage's limit surface, bind() is the factory of the BindTable, the immutable table of, for every
// skin vertex, the closest point of the limit surface (ptex face, u, v), plus everything needed to
// deform later without the original inputs (rest cage, bind-time skin, default frame weights).
// Deforming is evaluating the table over the same surface (deformer.h); the table serializes to
// the versioned format of bind_io.h.
//
//   auto surface = ptf::LimitSurface::create(cage.topology);
//   ptf::BindInputs in;
//   in.cage_positions = cage.positions;
//   auto table = std::make_shared<const ptf::BindTable>(ptf::bind(*surface, skin, in));
//   const ptf::Deformer deformer(table, surface);
#pragma once

#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <vector>

#include "ptframes/cage.h"
#include "ptframes/frame.h"
#include "ptframes/limit_surface.h"
#include "ptframes/span.h"

namespace ptf {

/// Settings of a bind (the same for every skin bound alike); per-call data is in BindInputs.
struct BindOptions {
  /// Grid cells per ptex-face side of the tessellation that seeds the closest-point search, 1..64;
  /// 0: by skin density (1 below 2 skin vertices per ptex face, 2 below 20, 3 below 200, else 4),
  /// so that a sparse skin on a dense cage does not pay for an index it barely uses. Any rate gives
  /// the same closest points (the search is bounded by each cell's sagitta); only the cost differs.
  int tessellation_rate = 0;
  /// Newton iterations per ptex face visited while refining a closest point.
  int max_newton_iterations = 40;
  /// Skin vertices farther than this from the limit surface stay unbound (they pass through
  /// unchanged and are counted in BindTable::unbound_count()); infinity binds every vertex.
  double max_distance = std::numeric_limits<double>::infinity();
  /// Refuse (ptf::Error(ResourceLimit)) a bind whose estimated memory exceeds this many bytes;
  /// 0: no limit (running out of memory is still ptf::Error(ResourceLimit), never an abort).
  size_t memory_limit_bytes = 0;
  /// Frame weights of vertices without per-vertex weights (default: POLY_TRANSLATION).
  FrameWeights default_weights = frame_type_weights(FrameType::PolyTranslation);

  /// Checks the settings: tessellation_rate in [0, 64], max_newton_iterations in [1, 1000],
  /// max_distance > 0, default_weights in [0, 1]; throws ptf::Error(OutOfRange) naming the first
  /// that is not. bind() calls it.
  void validate() const;
};

/// What one bind reads besides the skin positions (mirrors DeformInputs).
struct BindInputs {
  /// #V*3 rest positions of the cage whose topology the surface has. Required.
  Span<const float> cage_positions;
  /// Optional per-vertex translation weights t (#N values in [0,1]); empty: default_weights.
  Span<const float> translation_weights;
  /// Optional per-vertex rotation weights r (#N values in [0,1]); empty: default_weights.
  Span<const float> rotation_weights;
  /// Optional skin faces (#F sizes, sum(sizes) indices into the skin), stored with the table only
  /// so that tools can write the deformed skin as a mesh without the original file (`ptf deform`
  /// without --mesh). The binding itself never uses them.
  Span<const int> skin_face_sizes;
  Span<const int> skin_face_vertices;
  /// Called with the fraction done (0..1) a few times a second, on the calling thread; return
  /// false to cancel (bind() then throws ptf::Error(Cancelled)). Empty: no reports.
  std::function<bool(double fraction)> progress;
};

/// One skin vertex's bound location. ptex_face is -1 for an unbound vertex.
struct BoundLocation {
  int32_t ptex_face = -1;
  float u = 0.0f;
  float v = 0.0f;
};

class BindTable {
 public:
  BindTable() = default;

  /// Assembles a table from its parts, validating every invariant (sizes, ranges, finiteness,
  /// topology). Used by the deserializer; throws ptf::Error.
  ///   rest_cage            the bound cage (validate_cage)
  ///   surface              its limit surface options (LimitSurfaceOptions::validate)
  ///   rest_skin            #N*3 bind-time skin positions, N >= 1, finite
  ///   locations            #N bound locations (ptex_face -1: unbound; else a ptex face of the
  ///                        cage and u, v in [0,1])
  ///   translation_weights  #N default t in [0,1]
  ///   rotation_weights     #N default r in [0,1]
  ///   skin_face_sizes      optional #F skin face sizes (>= 3)
  ///   skin_face_vertices   sum(skin_face_sizes) indices into the skin
  BindTable(Cage rest_cage, LimitSurfaceOptions surface, std::vector<float> rest_skin,
            std::vector<BoundLocation> locations, std::vector<float> translation_weights,
            std::vector<float> rotation_weights, std::vector<int> skin_face_sizes = {},
            std::vector<int> skin_face_vertices = {});
  /// The same over a limit surface, whose topology and options the table takes: the topology is
  /// validated by the surface's construction, so only the positions are checked
  /// (validate_positions) and the rest as above. What bind() builds; throws ptf::Error.
  ///   rest_positions  #V*3 rest positions of the surface's cage
  BindTable(const LimitSurface& surface, std::vector<float> rest_positions,
            std::vector<float> rest_skin, std::vector<BoundLocation> locations,
            std::vector<float> translation_weights, std::vector<float> rotation_weights,
            std::vector<int> skin_face_sizes = {}, std::vector<int> skin_face_vertices = {});

  const Cage& rest_cage() const { return rest_cage_; }
  const LimitSurfaceOptions& surface_options() const { return surface_; }
  size_t skin_vertex_count() const { return locations_.size(); }
  /// #N*3 skin positions at bind time.
  const std::vector<float>& rest_skin() const { return rest_skin_; }
  /// #N bound locations, in skin order.
  const std::vector<BoundLocation>& locations() const { return locations_; }
  /// #N default translation / rotation weights (from the bind options).
  const std::vector<float>& translation_weights() const { return translation_weights_; }
  const std::vector<float>& rotation_weights() const { return rotation_weights_; }
  /// Optional skin faces (empty when the bind had none): #F sizes and their vertex indices.
  const std::vector<int>& skin_face_sizes() const { return skin_face_sizes_; }
  const std::vector<int>& skin_face_vertices() const { return skin_face_vertices_; }
  size_t unbound_count() const;

  bool operator==(const BindTable& o) const;

 private:
  Cage rest_cage_;
  LimitSurfaceOptions surface_;
  std::vector<float> rest_skin_;
  std::vector<BoundLocation> locations_;
  std::vector<float> translation_weights_;
  std::vector<float> rotation_weights_;
  std::vector<int> skin_face_sizes_;
  std::vector<int> skin_face_vertices_;

  /// The invariants the constructors check (the topology only when `topology` is set).
  void validate(bool topology) const;
};

/// Binds every skin vertex to the closest point of a cage's limit surface: a tessellation of the
/// limit surface in an Embree BVH gives the start, Newton iterations on the patches (crossing ptex
/// borders) refine it. The result's distance exceeds the true minimum by at most ~1e-4 of the
/// cage's bounding-box diagonal (see tests/core/bind_test.cpp). The topology is the surface's
/// (validated when it was created, not again here); hand the same surface to the Deformer of the
/// result, which then does not build it again.
///   surface         the cage's limit surface (LimitSurface::create); its options are the table's
///   skin_positions  #N*3 skin vertex positions, N >= 1, finite
///   inputs          the cage's rest positions (validated here: validate_positions), optional
///                   per-vertex weights and skin faces, the progress callback
///   options         settings (validated here: BindOptions::validate)
/// Throws ptf::Error: for bad input, when cancelled (ErrorCode::Cancelled), and when out of memory
/// (ErrorCode::ResourceLimit, "out of memory while binding N skin vertices").
BindTable bind(const LimitSurface& surface, Span<const float> skin_positions,
               const BindInputs& inputs, const BindOptions& options = {});

/// Checks that a cage topology is the one a table was bound to; throws ptf::Error(TopologyMismatch)
/// naming the first difference ("affector vertices changed from 8 to 9", "affector faces changed
/// from 6 to 7", "affector face 3 changed").
void check_same_topology(const CageTopology& bound, const CageTopology& now);

}  // namespace ptf
