// ptframes — deforming a skin with a BindTable (DreamWorks TM 2013-001, eq. 2).
//
// For every bound skin vertex with weights (t, r):
//     x_w    = lerp(limit point, cage point, t)
//     R_w    = nlerp(limit rotation, cage rotation, r)
//     offset = R_w(rest)^T (v_src - x_w(rest))
//     v'     = R_w(now) offset + x_w(now)
//     v_out  = lerp(v_in, v', strength * influence)
// `rest` is the bind-time cage stored in the table, `now` the current cage. The offset is taken in
// the rest frame every time, so weights may change after binding. v_src is the current input v_in
// (OffsetSource::Input: upstream changes to the skin such as shape keys are carried along) or the
// bind-time skin (OffsetSource::Bind: the skin follows the affector alone and v_in only enters the
// blend, as Blender's Surface Deform does; use it when the skin's upstream deformers also drive the
// affector, e.g. one armature deforming both).
//
// Decisions that a rigid motion of the cage must not switch are taken at the rest pose: where a
// vertex's limit derivatives degenerate (frame.h's fallbacks: nearer the ptex face centre, then the
// cage frame), which fallback it uses is chosen once, with a margin, and a pose only goes further
// down the list where that one degenerates too; fractional rotation weights blend along the arc
// the rest frames were blended along (the shorter one at rest, followed continuously), not the
// pose's own shorter arc, which flips under rounding when the two frames are ~180 degrees apart.
//
// A Deformer is the runtime cache of a table over its limit surface: the rest frames, built once,
// and the buffers of the last pose (proportional to the cage), which the next deform() reuses.
// deform() is const and thread-safe (overlapping calls each get their own buffers); it runs in
// parallel (TBB) and its output is bit-identical whatever the number of threads (on one CPU: the
// vectorised kernel uses FMA where the CPU has it).
#pragma once

#include <memory>
#include <optional>
#include <vector>

#include "ptframes/bind_table.h"
#include "ptframes/span.h"

namespace ptf {

/// Which skin positions the offsets are measured from (see above).
enum class OffsetSource {
  Input,  ///< the current input positions (upstream changes carried along)
  Bind,   ///< the bind-time skin (the affector alone moves the skin)
};

struct DeformInputs {
  /// #V*3 current cage positions (same topology as the bound cage). Required.
  Span<const float> cage_positions;
  /// #N*3 input skin positions; empty: the bind-time skin.
  Span<const float> skin_positions;
  /// #N translation weights t in [0,1]; empty: the table's.
  Span<const float> translation_weights;
  /// #N rotation weights r in [0,1]; empty: the table's.
  Span<const float> rotation_weights;
  /// With translation_weights empty: this t for every vertex (unset: the table's weights).
  std::optional<float> uniform_translation_weight;
  /// With rotation_weights empty: this r for every vertex (unset: the table's weights).
  std::optional<float> uniform_rotation_weight;
  /// #N per-vertex influence in [0,1] (a vertex group); empty: 1 everywhere.
  Span<const float> influence;
  /// Global blend between input (0) and deformed (1) positions, in [0,1].
  float strength = 1.0f;
  /// Where offsets are measured from.
  OffsetSource offsets = OffsetSource::Input;
};

/// What a Deformer keeps and does per pose (diagnostics for benchmarks and tests).
struct DeformerStats {
  size_t bound_vertices = 0;    ///< skin vertices with a binding
  size_t stencil_vertices = 0;  ///< of those, evaluated from per-vertex limit stencils (sparse
                                ///< patches: around extraordinary vertices, along creases)
  size_t stencil_groups = 0;    ///< kernel groups of those (up to 8 vertices each; the faces
                                ///< around a pole, holding a few each, share groups)
  size_t patches = 0;           ///< surface patches holding bound vertices
  size_t rooted_patches = 0;    ///< of those, sparse deep patches evaluated from the exact patch
                                ///< of their depth-2 ancestor (cages isolated deeper than 2)
  int surface_depth = 0;        ///< how deep the surface it reads isolates smooth extraordinary
                                ///< vertices: the given surface's, or its deeper copy's (6) when
                                ///< the skin is dense beside one of valence above 16
  size_t pose_points = 0;       ///< patch control points computed per pose
  size_t pose_weights = 0;      ///< stencil and mask weights those points read per pose
  size_t refined_points = 0;    ///< of the pose points, those refined level by level through
                                ///< their subdivision masks (near high-valence vertices)
  size_t refinement_steps = 0;  ///< points a pose computes for them (they and what they read)
  size_t skin_blocks = 0;       ///< blocks of consecutive skin vertices deformed apart (one
                                ///< per 16k vertices or more, a power of two: each writes output
                                ///< cache lines of its own)
  size_t runtime_bytes = 0;     ///< the cache's own memory (layout, rest frames, stencils; the
                                ///< shared limit surface and the table not included)
};

class Deformer {
 public:
  /// Builds the runtime cache (rest frames, the patches and stencils the skin reads) of a table
  /// over its limit surface, which the caller creates (LimitSurface::create with the table's
  /// rest_cage().topology and surface_options()) or already has (the one the table was bound
  /// to: nothing is built again). A skin dense beside a smooth extraordinary vertex of valence
  /// above 16 is read from a deeper copy of the surface (isolated to depth 6, built on the first
  /// such deformer and kept by the surface for the next: DeformerStats::surface_depth), the same
  /// limit to rounding. Throws ptf::Error.
  ///   table    the binding, shared (the deformer keeps it); not null (else ErrorCode::EmptyMesh)
  ///   surface  the table's limit surface, shared; not null (EmptyMesh); one of another topology
  ///            or other options is refused (ErrorCode::TopologyMismatch)
  Deformer(std::shared_ptr<const BindTable> table, std::shared_ptr<const LimitSurface> surface);
  ~Deformer();
  Deformer(const Deformer&) = delete;
  Deformer& operator=(const Deformer&) = delete;

  const BindTable& table() const { return *table_; }

  /// Deforms the skin. All inputs are validated before anything is written (sizes, finiteness,
  /// weight ranges); on error ptf::Error is thrown and `out` is untouched. The skin's input
  /// positions are checked where they are read: with OffsetSource::Bind, strength 1 and no
  /// influence only unbound vertices read them (they pass through).
  ///   out  #N*3 output positions; may alias inputs.skin_positions (in-place deform)
  void deform(const DeformInputs& inputs, Span<float> out) const;

  /// The instruction set the vectorised kernel was built for and runs here ("x86-64-v3" with AVX2
  /// and FMA, else "baseline"; PTF_KERNEL=baseline in the environment forces the latter).
  const char* kernel_isa() const;

  DeformerStats stats() const;

 private:
  struct Impl;  // src/deformer.cpp
  std::shared_ptr<const BindTable> table_;
  std::unique_ptr<Impl> impl_;
};

}  // namespace ptf
