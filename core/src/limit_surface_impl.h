// Internals of ptf::LimitSurface shared by the bind and deform code (not installed).
#pragma once

#include <opensubdiv/far/patchMap.h>
#include <opensubdiv/far/patchTable.h>
#include <opensubdiv/far/topologyRefiner.h>

#include <array>
#include <atomic>
#include <memory>
#include <mutex>
#include <vector>

#include "exact_patch.h"
#include "ptframes/limit_surface.h"

namespace ptf {

namespace Far = OpenSubdiv::Far;

/// Every control point (the refined vertices of all levels, then OpenSubdiv's local points) as a
/// weighted sum of cage vertices. Stencils live in blocks in the order they were built (so the
/// table is never reallocated while it grows); stencil i is entries [offset[i], offset[i] +
/// size[i]) of block block[i].
struct ControlStencils {
  struct Block {
    std::vector<int> vertex;     ///< cage vertex per weight
    std::vector<double> weight;  ///< weight per entry
  };
  std::vector<Block> blocks;
  std::vector<int> block;   ///< #control points
  std::vector<int> offset;  ///< #control points
  std::vector<int> size;    ///< #control points

  struct Stencil {
    const int* vertex;
    const double* weight;
    int size;
  };
  Stencil operator[](int i) const {
    const Block& b = blocks[static_cast<size_t>(block[static_cast<size_t>(i)])];
    const size_t o = static_cast<size_t>(offset[static_cast<size_t>(i)]);
    return {b.vertex.data() + o, b.weight.data() + o, size[static_cast<size_t>(i)]};
  }
  int count() const { return static_cast<int>(size.size()); }
  /// The stencils of `points` (indices into this table), in that order, in one block.
  ControlStencils compact(const std::vector<int>& points) const;
};

/// One refinement level's subdivision masks as recorded from Far::PrimvarRefiner: child vertex c
/// of the level (control point first + c) is the weighted sum of entries [begin[c], end[c]) of
/// control points named by their index over all levels (parents in the level above, or face
/// points of the same level, which `order` puts first).
struct LevelMasks {
  int first = 0;  ///< control point index of the level's first vertex
  std::vector<int> begin, end;
  std::vector<int> source;
  std::vector<double> weight;
  std::vector<int> order;  ///< children: those that depend on the level above only, then the rest
  int from_parents = 0;    ///< how many of `order` depend on the level above only
};

/// What LimitSurface::create builds: the public interface over its data. Every LimitSurface is one
/// (its constructor is protected and nothing else derives from it).
struct LimitSurfaceImpl final : LimitSurface {
  CageTopology topology;
  LimitSurfaceOptions options;

  std::unique_ptr<Far::PatchTable> patches;
  std::unique_ptr<Far::PatchMap> patch_map;
  /// How every control point the patches index follows from the cage: the refined vertices level
  /// by level (small masks), then OpenSubdiv's local points (patches->GetLocalPointStencilTable,
  /// over refined vertices). The refiner itself is released after the build.
  std::vector<LevelMasks> levels;
  int cage_vertices = 0;
  int refined_vertices = 0;  ///< cage vertices + every refined level
  int local_points = 0;
  /// The exact patches' rings after their first kSteppedLevels steps (ExactPatch::stepped),
  /// control points after the local points: LimitSurface::evaluate reads a point in the regular
  /// quarters of those levels as one bicubic patch of them (all but 1/64 of a patch's domain).
  /// Nothing else reads them (patches are evaluated from their rings).
  static constexpr int kSteppedLevels = 3;
  int stepped_points = 0;

  /// The stencils over cage vertices of control points `points` (indices as in the patch table):
  /// stencil i of the result is that of points[i]. Only those points and what they depend on are
  /// factorized, so a deformer that reads a few patches pays for a few patches.
  ControlStencils factorize(const std::vector<int>& points) const;
  /// The stencils over cage vertices of control points `points` and of every point they depend
  /// on, indexed by control point (the entries of other points are meaningless): what factorize
  /// compacts.
  ControlStencils factorize_closure(const std::vector<int>& points) const;
  /// Visits the mask of control point p past the cage as (source control point, weight): its
  /// subdivision mask (a refined vertex) or its OpenSubdiv local-point stencil (over refined
  /// vertices). Cage vertices have none.
  template <class Visit>
  void visit_mask(int p, const Visit& visit) const;
  /// Entries of p's mask (0 for a cage vertex).
  int mask_size(int p) const;
  /// The stencils of every control point (indexed as in the patch table), factorized on first use
  /// and then kept: what deformers of dense skins share. With bilinear end caps the local points'
  /// stencils are empty (nothing reads them).
  const ControlStencils& all_stencils() const;
  /// Whether all_stencils() has been built (by a deformer of a dense skin): later deformers of
  /// the affector share it for free.
  bool has_all_stencils() const { return all_ready.load(std::memory_order_acquire); }

  mutable std::once_flag all_once;
  mutable ControlStencils every_point;
  mutable std::atomic<bool> all_ready{false};

  std::vector<int> face_offset;   ///< #F offset of each face in topology.face_vertices
  std::vector<int> ptex_first;    ///< #F first ptex id of each face
  std::vector<int> ptex_to_face;  ///< #ptex cage face
  std::vector<int> ptex_sub;      ///< #ptex sub-quad index within an n-gon, -1 for a quad face
  std::vector<std::array<int, 4>> ptex_adjacent;  ///< #ptex neighbour across edges 0..3, -1: none
                                                  ///< (or no surface there)
  std::vector<char> ptex_surface;  ///< #ptex whether the ptex face has patches (not a hole)

  /// Patches evaluated exactly (exact_patch.h) instead of OpenSubdiv's Gregory end cap: those of
  /// a quad with one smooth extraordinary corner of valence at most kMaxExactValence (inside, or on
  /// a boundary under the crease rule) and no other crease, boundary or hole in its ring.
  struct ExactPatch {
    int valence = 0;
    int corner = 0;   ///< the extraordinary corner: 0..3 for the patch's (0,0), (1,0), (1,1), (0,1)
    int ring = 0;     ///< offset of its 2N + 8 control points in exact_points (exact_patch.h order)
    int stepped = 0;  ///< control point index of its levels x (2N + 17) stepped points
    int step = 0;     ///< its ring's subdivision step in ring_steps
    int levels = 0;   ///< stepped levels kept (kSteppedLevels on a patch of depth 2, else 0)
  };
  std::vector<int> exact_of_patch;  ///< #patches (PatchHandle::patchIndex): into exact_patches,
                                    ///< -1 for OpenSubdiv's own patch
  std::vector<ExactPatch> exact_patches;
  std::vector<int> exact_points;
  std::vector<RingSubdivision> ring_steps;  ///< one per valence and absent boundary face in use
  int max_patch_points = 20;                ///< the most points a patch has (20: Gregory)
  /// Deep patches evaluated from the exact patch of their depth-2 ancestor instead (rooted): the
  /// same surface (every end cap of such a cage is exact, its other patches regular), from the
  /// ancestor's ring of 2N + 8 level-2 points in place of 16 or 2N + 8 points refined up to
  /// kDeepIsolation - 2 levels deeper. A deformer evaluates its sparse deep patches so (their
  /// vertices carry weights over the cage either way): on the UV sphere, skin vertices at a pole or
  /// a triangle centre otherwise made it factorize the stencils of every refined point there
  /// (number_points: 9.4 of an 18.6 ms build at 40k). Empty where nothing is isolated deeper
  /// than 2.
  std::vector<int> root_of_patch;  ///< #patches: into root_patches, -1 for none
  std::vector<ExactPatch> root_patches;
  std::vector<Far::PatchParam> root_params;  ///< per root patch: its depth-2 ptex region
  /// #patches: patch p's rooted handle (patchIndex p + GetNumPatchesTotal()), set where it has
  /// a root. patch_points and basis take it as they take OpenSubdiv's, patch_param gives the
  /// deep patch's own parameter range.
  std::vector<Far::PatchTable::PatchHandle> rooted_handles;
  /// Patch indices a handle may carry: OpenSubdiv's, then their rooted ones.
  int handle_count() const { return 2 * patches->GetNumPatchesTotal(); }
  /// Patch h's rooted handle, or null when it has no root.
  const Far::PatchTable::PatchHandle* rooted(const Far::PatchTable::PatchHandle& h) const {
    if (root_of_patch.empty() || root_of_patch[static_cast<size_t>(h.patchIndex)] < 0)
      return nullptr;
    return &rooted_handles[static_cast<size_t>(h.patchIndex)];
  }
  bool is_rooted(const Far::PatchTable::PatchHandle& h) const {
    return h.patchIndex >= patches->GetNumPatchesTotal();
  }
  /// A rooted handle's root, into root_patches and root_params.
  int root_index(const Far::PatchTable::PatchHandle& h) const {
    return root_of_patch[static_cast<size_t>(h.patchIndex - patches->GetNumPatchesTotal())];
  }
  /// The parameter range of h's patch (a rooted handle's: its deep patch's).
  Far::PatchParam patch_param(const Far::PatchTable::PatchHandle& h) const {
    Far::PatchTable::PatchHandle base = h;
    if (is_rooted(h)) base.patchIndex -= patches->GetNumPatchesTotal();
    return patches->GetPatchParam(base);
  }
  /// Whether h is evaluated as a regular bicubic patch (not exact, not Gregory, not rooted).
  bool is_regular(const Far::PatchTable::PatchHandle& h) const {
    return !is_rooted(h) &&
           patches->GetPatchArrayDescriptor(h.arrayIndex).GetType() ==
               Far::PatchDescriptor::REGULAR &&
           exact_of_patch[static_cast<size_t>(h.patchIndex)] < 0;
  }

  /// The depth smooth extraordinary vertices were isolated to: options.smooth_level, or 2 when all
  /// of them are evaluated exactly (limit_surface.cpp).
  int smooth_isolation = 0;
  /// The highest valence of an exact patch a deformer reads at depth 2 whatever its skin: a skin
  /// vertex there carries weights over about 2N + 8 cage vertices, which near the valences 3 to 6
  /// of the body, the car or the pawn cost 1.3 to 1.5 times a regular vertex per frame, but beside
  /// a valence-64 pole 4.3 times (the UV sphere, BM_DeformPlacement). Deformers of skins dense
  /// there read the deeper copy instead (deeper()).
  static constexpr int kShallowValence = 16;
  /// The depth of deeper(): kDeepIsolation (6, limit_surface.cpp) or the smooth level if
  /// shallower, where this surface is isolated to 2 and has an exact patch above kShallowValence;
  /// else 0 (no deeper copy).
  int deeper_isolation = 0;
  /// The same surface (the same topology, options and ptex faces, its limit the same to rounding)
  /// isolated to deeper_isolation, with its sparse deep patches rooted: built on the first call
  /// (thread-safe) and kept, so that every deformer of the affector that wants it shares it. Null
  /// when there is none (deeper_isolation 0, or an end cap that does not qualify deeper).
  std::shared_ptr<const LimitSurface> deeper() const;
  mutable std::once_flag deeper_once;
  mutable std::shared_ptr<const LimitSurface> deeper_surface;
  /// Whether OpenSubdiv built bilinear end caps (every one then an exact patch: their local
  /// points, the corners' limit points, are read by nothing) rather than Gregory ones.
  bool bilinear_end_caps = false;

  /// The control points a patch is evaluated from: an exact patch's ring, else OpenSubdiv's
  /// patch vertices.
  struct PatchPoints {
    const int* index;
    int count;
  };
  PatchPoints patch_points(const Far::PatchTable::PatchHandle& h) const;
  /// The exact patch h is evaluated as (its root's for a rooted handle), or null.
  const ExactPatch* exact_of(const Far::PatchTable::PatchHandle& h) const;
  /// The basis of patch h at ptex location (u, v): weights over patch_points(h) of the position
  /// and its derivatives in the ptex face's parameters (n-gon sub-quads corrected, see
  /// derivative_correction), the second ones when their pointers are not null. Returns the number
  /// of points (at most max_patch_points).
  int basis(const Far::PatchTable::PatchHandle& h, double u, double v, double* wP, double* wDu,
            double* wDv, double* wDuu = nullptr, double* wDuv = nullptr,
            double* wDvv = nullptr) const;

  /// Patch containing (u,v) of ptex face p; never null for a validated cage.
  const Far::PatchTable::PatchHandle& find_patch(int p, double u, double v) const;
  /// The limit positions of ptex face p on an n x n grid, (i, j) at u = i / (n - 1), v = j / (n -
  /// 1), into out (#n*n by 3, row j after row j - 1) when one regular patch covers the face (the
  /// same values LimitSurface::evaluate gives, without a patch lookup per point); false, with out
  /// untouched, otherwise.
  ///   cp  #control points by 3, LimitSurface::compute_control_points
  ///   n   >= 2
  bool regular_grid(const double* cp, int p, int n, double* out) const;

  /// Scale that corrects OpenSubdiv 3.5's derivative weights: EvaluateBasis scales by 2^depth, but
  /// the sub-quads of an n-gon start at depth 1 (their parameter spans 2^(depth-1) patches).
  static double derivative_correction(const Far::PatchParam& param) {
    return param.NonQuadRoot() ? 0.5 : 1.0;
  }
};

template <class Visit>
void LimitSurfaceImpl::visit_mask(int p, const Visit& visit) const {
  if (p < cage_vertices) return;
  if (p >= refined_vertices) {
    const Far::StencilTableReal<double>& local = *patches->GetLocalPointStencilTable<double>();
    const int i = p - refined_vertices;
    const size_t o = static_cast<size_t>(local.GetOffsets()[static_cast<size_t>(i)]);
    for (int k = 0; k < local.GetSizes()[static_cast<size_t>(i)]; ++k)
      visit(local.GetControlIndices()[o + static_cast<size_t>(k)],
            local.GetWeights()[o + static_cast<size_t>(k)]);
    return;
  }
  size_t l = 0;
  while (l + 1 < levels.size() && p >= levels[l + 1].first) ++l;
  const LevelMasks& L = levels[l];
  const size_t c = static_cast<size_t>(p - L.first);
  for (int e = L.begin[c]; e < L.end[c]; ++e)
    visit(L.source[static_cast<size_t>(e)], L.weight[static_cast<size_t>(e)]);
}

/// OpenSubdiv's local points' stencils (over refined vertices) of a patch table, checked once
/// (control_stencils.cpp): null when the table has no local points.
///   refined_vertices  cage vertices + every refined level
/// Throws Error(DegenerateGeometry) when a stencil names a vertex out of range.
const Far::StencilTableReal<double>* checked_local_points(const Far::PatchTable& patches,
                                                          int refined_vertices);

/// The data of a surface (every LimitSurface is a LimitSurfaceImpl).
inline const LimitSurfaceImpl& surface_impl(const LimitSurface& surface) {
  return static_cast<const LimitSurfaceImpl&>(surface);
}

}  // namespace ptf
