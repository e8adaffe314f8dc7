// The Deformer's runtime cache (internal, not installed): what deformer_layout.cpp builds from a
// binding once, what deformer.cpp prepares per pose and runs the kernel over, and what the
// per-vertex path (deformer_scalar.cpp) reads for the vertices the kernel defers.
#pragma once

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdint>
#include <memory>
#include <mutex>
#include <utility>
#include <vector>

#include "deform_kernel.h"
#include "large_array.h"
#include "limit_surface_impl.h"
#include "ptframes/bind_table.h"
#include "scalar_rules.h"

namespace ptf {

/// Four floats in one SSE register (GCC/Clang vector extension: portable, no intrinsics).
typedef float v4sf __attribute__((vector_size(16)));
/// The same, loadable from any float address (std::vector only guarantees 16-byte alignment by
/// the allocator, which is not a language guarantee).
typedef float v4sf_unaligned __attribute__((vector_size(16), aligned(4)));

/// The pure rest frame (DeformerState::ensure_offsets numbering: 0 LL, 1 LC, 2 CL, 3 CC) that
/// frame weights (t, r) select, or -1 when they are not a pure type.
inline int pure_frame(float t, float r) {
  if ((t != 0.0f && t != 1.0f) || (r != 0.0f && r != 1.0f)) return -1;
  return 2 * static_cast<int>(r) + static_cast<int>(t);
}

/// A deep patch holding fewer skin vertices than this is evaluated from its depth-2 root
/// (LimitSurfaceImpl::rooted, DeformerState::find_patches): its 16 points would cost more per pose
/// than so few vertices' weights.
constexpr int kRootedBelow = 8;

/// Per-patch data the kernel needs, flattened out of Far::PatchTable.
struct PatchInfo {
  Far::PatchTable::PatchHandle handle;
  int cv_offset = 0;        ///< into the patch table's control vertex table
  int compact_offset = 0;   ///< into DeformerState::patch_cvs
  bool pose_points = true;  ///< its points are computed every pose (else its vertices are in
                            ///< stencil groups)
  int ncv = 0;              ///< control points of the patch (16 regular, 20 Gregory, 2N + 8
                            ///< exact near a valence-N vertex)
  bool regular = false;     ///< bicubic B-spline (16 CVs): the specialised path
  uint8_t boundary = 0;     ///< PatchParam boundary mask (phantom rows folded into the basis)
  float u0 = 0, v0 = 0;     ///< patch origin in ptex parameters
  float scale = 1;          ///< patch parameter per ptex parameter (2^(depth - nonquad))
  int ptex = -1;            ///< the ptex face the patch lies in
  int quad = -1;            ///< that face's cage sub-quad in CageState::corners (per block)

  /// The patch's own parameters (s, t) in [0, 1] of ptex parameters (u, v).
  void patch_coords(float u, float v, float& s, float& t) const {
    s = std::clamp(u * scale - u0, 0.0f, 1.0f);
    t = std::clamp(v * scale - v0, 0.0f, 1.0f);
  }
};

/// Per bound vertex: where to evaluate.
struct VertexSite {
  int patch = -1;  ///< index into PatchInfo, -1 unbound
  int ptex = -1;
  int quad = -1;  ///< the ptex face's cage sub-quad in CageState::corners
  float u = 0, v = 0;
};

/// Rest frames of a vertex (unit quaternions w,x,y,z and origins).
struct RestFrames {
  float ql[4], xl[3];  ///< limit
  float qc[4], xc[3];  ///< cage
};

/// Everything deform needs from one cage pose, computed once per pose (cost proportional to the
/// cage, not the skin).
struct CageState {
  const float* cage = nullptr;  ///< #V*3 the pose's cage positions (the caller's, while in use)
  /// #points*4 the patches' points as (x, y, z, 0) (DeformerState::patch_cvs numbering; only
  /// those of pose_cvs are computed, unless all_points): one 32-byte load per point for the local
  /// points.
  std::vector<double> cp;
  /// Whether cp also holds the points of the stencil groups' patches (the rest pose, whose
  /// verdicts read every bound vertex's patch points: DeformerState::rest_points).
  bool all_points = false;
  /// #quads*12 the cage sub-quads of the ptex faces each block reads (DeformerState::quad_ptex):
  /// corner 0 and the offsets of corners 1-3 (kernel::Pose)
  std::vector<float> corners;
  /// Whether `corners` holds this pose's sub-quads: a pose whose every vertex takes LIMIT reads
  /// no cage in the kernel, and prepare skips them (quad() computes one when asked).
  bool has_corners = false;
  /// The sub-quad of site's ptex face in this pose as in `corners`: from there, or computed into
  /// `buf` (the same arithmetic, so the same floats).
  const float* quad(const LimitSurface& surface, const VertexSite& site, float buf[12]) const;
  /// Per regular patch in use: its 16 control points relative to the patch's first one, in float.
  /// Patches deep in an isolated region span 2^-8 of a face; relative coordinates keep their
  /// derivatives exact in float where absolute ones would not.
  std::vector<float> local_cvs;  ///< #regular*64: 16 points as (x, y, z, 0), one SIMD lane each
  std::vector<float> origins;    ///< #regular*3
  std::vector<double> refined;   ///< #steps*3 values of DeformerState::refinement's steps
  /// The rest pose only (the rest verdicts): per regular slot, each local point's distance from
  /// the slot's point 0 (#regular*16, from local_cvs), shared by all vertices of the patch.
  std::vector<double> local_lengths;
};

/// The runtime cache of a Deformer (its Impl).
struct DeformerState {
  std::shared_ptr<const LimitSurface> surface;
  std::vector<PatchInfo> patches;
  std::vector<int> regular_slot;  ///< per PatchInfo: index of its block in CageState::local_cvs, -1
  int regular_count = 0;
  std::vector<int32_t> slot_points;  ///< #regular_count*16 compact points of each regular slot
  /// Per ptex face, the cage vertices of its sub-quad's corners when it is a quad face's (the
  /// corners themselves), else -1 (an n-gon's sub-quad: midpoints and centroid).
  std::vector<std::array<int32_t, 4>> quad_vertices;
  /// The control points of the patches that hold a bound vertex (isolating many extraordinary
  /// vertices to depth 8 creates far more than a skin ever touches), numbered compactly.
  std::vector<int> patch_cvs;  ///< per patch (PatchInfo::compact_offset), compact points
  /// Their stencils: factorized for these points alone (own_stencils, per compact point), or, when
  /// the skin reads a large part of the surface, the surface's own table of every point, shared by
  /// the deformers of one affector (shared_stencils, by control point index).
  ControlStencils own_stencils;
  const ControlStencils* shared_stencils = nullptr;
  std::vector<int> points;  ///< compact point -> control point index
  ControlStencils::Stencil point_stencil(int compact) const {
    return shared_stencils ? (*shared_stencils)[points[static_cast<size_t>(compact)]]
                           : own_stencils[compact];
  }
  /// Of those, the points computed per pose (those of patches with pose_points), and their
  /// stencils copied contiguously in that order so a pose streams through them.
  std::vector<int> pose_cvs;        ///< compact points
  std::vector<int> stencil_begin;   ///< #pose_cvs+1
  std::vector<int> stencil_vertex;  ///< cage vertex per weight
  std::vector<double> stencil_weight;
  /// Pose points whose stencil over the cage is long (near a high-valence vertex: the points
  /// around a valence-64 pole have 65 to 130 weights) and longer than their subdivision mask are
  /// refined every pose instead, level by level through the masks (a few weights each), by a
  /// program of steps (their stencils above are empty). Step s is the sum over entries [begin[s],
  /// begin[s + 1]) of weight times source, a source below the cage's vertex count being a cage
  /// vertex, above it an earlier step (source - cage vertices). The steps come in waves, each
  /// reading only the cage and earlier waves: wave w is steps [wave_end[w - 1], wave_end[w]).
  struct PoseRefinement {
    std::vector<int> begin{0};  ///< #steps+1
    std::vector<int> source;
    std::vector<double> weight;
    std::vector<int> wave_end;
    /// (compact pose point, its step)
    std::vector<std::pair<int, int>> result;
    size_t steps() const { return begin.size() - 1; }
  } refinement;

  /// Vertices of patches too sparsely used to pay for their control points every pose (deep
  /// patches around extraordinary vertices and along semi-sharp creases, Gregory patches) carry
  /// their limit position and derivatives as weights over cage vertices instead, in groups of one
  /// ptex face (kernel::StencilGroup).
  std::vector<kernel::StencilGroup> stencil_groups;
  LargeVector<int32_t> support_vertex;  ///< set for every group by build_stencil_weights
  LargeVector<float> stencil_weights;

  /// The skin in blocks, each a region of the surface (units of consecutive vertices bisected by
  /// position or ptex face, balanced by an estimate of their work: find_patches), each with
  /// patches, groups and patch points of its own: a deform runs block by block, each block's patch
  /// points computed in the task that reads them, and every cache line of the output (but the few
  /// at a unit's ends) written by one thread. Groups that mix the blocks' vertices made two threads
  /// write the same lines: on two cores each ran 1.6-1.8 times slower than alone (two Deformers
  /// of half a 40k skin each ran a frame in 128 us, one of the whole skin in 211, measured on the
  /// body cage).
  std::vector<size_t> block_patch_begin;  ///< #blocks+1 into patches
  std::vector<size_t> block_group_begin;  ///< #blocks+1 into groups, each even
  std::vector<int> block_regular_begin;   ///< #blocks+1 into the regular slots (local_cvs)
  std::vector<size_t> block_point_begin;  ///< #blocks+1 into points (numbered per block)
  std::vector<int> block_pose_begin;      ///< #blocks+1 into pose_cvs
  std::vector<int> block_result_begin;    ///< #blocks+1 into refinement.result
  /// The ptex faces whose cage sub-quads each block reads (PatchInfo::quad, StencilGroup::quad
  /// index this), blocks one after the other: a block computes its own every pose.
  std::vector<int> quad_ptex;
  std::vector<int> block_quad_begin;  ///< #blocks+1 into quad_ptex
  size_t block_count() const { return block_group_begin.size() - 1; }

  /// Bound skin vertices in slots: per block sorted by patch, kernel::kLanes slots per group,
  /// padding slots copying a valid one of their group so that every lane computes finite values.
  const kernel::Kernel* kern = nullptr;
  std::vector<kernel::Patch> kernel_patches;  ///< per PatchInfo
  std::vector<kernel::Group> groups;
  std::vector<int32_t> slot_vertex;   ///< #slots skin vertex
  std::vector<int32_t> slot_patch;    ///< #slots patch (index into patches)
  std::vector<float> slot_u, slot_v;  ///< #slots ptex parameters
  /// Set for every slot by build_rest_frames.
  LargeVector<float> rest;  ///< kernel::kRestPlanes planes of #slots floats
  /// kernel::kOffsetPlanes planes of #slots floats: the bind-time skin's offsets in the four pure
  /// rest frames, three planes each (kOffLL, kOffLC, kOffCL, kOffCC). Only the binding's own
  /// frame type's are computed at build (when all its vertices share one pure type, as the
  /// modifier binds); another's on the first deform that reads it (ensure_offsets). Planes never
  /// computed are never written, so their pages are never touched: 36 of a slot's 104 bytes of
  /// rest data that a Blender bind no longer pays for.
  LargeVector<float> bind_offsets;
  const float* rest_skin = nullptr;  ///< the table's bind-time skin (#N*3), for ensure_offsets
  mutable std::once_flag offsets_once[4];
  mutable std::atomic<bool> offsets_done[4] = {};
  /// Computes the offsets in pure rest frame `frame` (0 LL, 1 LC, 2 CL, 3 CC: kOffLL / 3 ...)
  /// unless they are; thread-safe.
  void ensure_offsets(int frame) const;
  std::vector<int32_t> unbound;  ///< skin vertices without a binding (passed through)
  /// Per slot, where its limit rotation comes from (LimitRule), chosen at the rest pose.
  std::vector<uint8_t> limit_rule;
  /// Per group, the lanes whose limit rule is not kDirect (bit l: lane l): the kernel defers them.
  std::vector<uint8_t> group_nondirect;
  std::vector<uint8_t> group_cage_newell;  ///< #groups, kernel::Layout::group_cage_newell
  /// Whether a slot's cage rotation is the Newell normal by its rest rule (choose_cage_newell).
  bool cage_by_newell(size_t slot) const {
    return (group_cage_newell[slot / kernel::kLanes] >> (slot % kernel::kLanes) & 1u) != 0;
  }

  size_t slot_count() const { return slot_vertex.size(); }
  VertexSite site(size_t slot) const {
    const int patch = slot_patch[slot];
    const PatchInfo& pi = patches[static_cast<size_t>(patch)];
    return {patch, pi.ptex, pi.quad, slot_u[slot], slot_v[slot]};
  }
  RestFrames rest_frames(size_t slot) const {
    RestFrames rf;
    const size_t S = slot_count();
    for (int k = 0; k < 4; ++k) {
      rf.ql[k] = rest[(kernel::kQl + k) * S + slot];
      rf.qc[k] = rest[(kernel::kQc + k) * S + slot];
    }
    for (int k = 0; k < 3; ++k) {
      rf.xl[k] = rest[(kernel::kXl + k) * S + slot];
      rf.xc[k] = rest[(kernel::kXc + k) * S + slot];
    }
    return rf;
  }
  void set_rest_frames(size_t slot, const RestFrames& rf) {
    const size_t S = slot_count();
    for (int k = 0; k < 4; ++k) {
      rest[(kernel::kQl + k) * S + slot] = rf.ql[k];
      rest[(kernel::kQc + k) * S + slot] = rf.qc[k];
    }
    for (int k = 0; k < 3; ++k) {
      rest[(kernel::kXl + k) * S + slot] = rf.xl[k];
      rest[(kernel::kXc + k) * S + slot] = rf.xc[k];
    }
  }
  kernel::Layout layout() const {
    return {groups.data(),
            kernel_patches.data(),
            slot_vertex.data(),
            slot_patch.data(),
            slot_u.data(),
            slot_v.data(),
            rest.data(),
            bind_offsets.data(),
            slot_count(),
            stencil_groups.data(),
            support_vertex.data(),
            stencil_weights.data(),
            group_nondirect.data(),
            group_cage_newell.data()};
  }

  /// The pose state of cage positions cage_P; corners: whether to compute every sub-quad (false
  /// when no vertex reads the cage in the kernel: CageState::quad computes the few others need);
  /// patch_points: whether to compute every patch point and regular patch's local points (false:
  /// the caller calls prepare_block per block).
  void prepare(const float* cage_P, CageState& st, bool corners = true,
               bool patch_points = true) const;
  /// prepare's last step for the regular patches [r0, r1): their points relative to their first
  /// (CageState::local_cvs, origins), from CageState::cp. nested: in parallel (else on this
  /// thread alone), likewise below.
  void local_points(CageState& st, int r0, int r1, bool nested = true) const;
  /// Block b's pose state that prepare(..., patch_points = false) left out: its patch points
  /// (CageState::cp: from their stencils, or the refined values of those refined) and its regular
  /// patches' local points.
  void prepare_block(const float* cage_P, CageState& st, size_t b, bool nested = true) const;
  /// Pose points [k0, k1) of pose_cvs from their stencils into CageState::cp.
  void pose_points(const float* cage_P, CageState& st, int k0, int k1, bool nested = true) const;
  /// prepare's refinement of the pose points with long stencils (PoseRefinement), wave by wave.
  void refine(const float* cage_P, CageState& st) const;

  /// The last pose's state, lent to the next deform: its buffers are reused instead of
  /// allocated, faulted in and zeroed every frame (for a cage with many extraordinary vertices
  /// that is tens of MB and a third of the frame). A deform that finds it lent (a concurrent
  /// one) builds its own.
  mutable std::mutex spare_mutex;
  mutable std::unique_ptr<CageState> spare_state;
  std::unique_ptr<CageState> borrow_state() const {
    std::unique_lock<std::mutex> lock(spare_mutex, std::try_to_lock);
    if (lock.owns_lock() && spare_state) return std::move(spare_state);
    return std::make_unique<CageState>();
  }
  /// Gives a borrowed state back for the next deform, unless another deform gave its own back
  /// first (st keeps it then, and frees it).
  void return_state(std::unique_ptr<CageState>& st) const {
    std::lock_guard<std::mutex> lock(spare_mutex);
    if (!spare_state) spare_state.swap(st);
  }
  /// Builds the cache from a binding on `surface` (set, with `kern`, before): the steps below in
  /// order (deformer_layout.cpp).
  void build(const BindTable& t);
  /// The patch of every bound vertex, looked up once per vertex (PatchInfo shared per patch):
  /// vertex_patch[i] indexes patches (-1 unbound), patch_vertices counts the vertices per patch.
  void find_patches(const BindTable& t, std::vector<int>& vertex_patch,
                    std::vector<int>& patch_vertices);
  /// The patches' points numbered compactly (shared between patches) and their stencils; when
  /// they are its own (not the surface's shared table), returns the stencils of everything they
  /// depend on (LimitSurfaceImpl::factorize_closure, by control point) for build_pose_stencils.
  ControlStencils number_points();
  /// Sets which patches compute their points every pose (not in stencil groups) and their kernel
  /// patches; returns which compact points a pose computes.
  std::vector<char> place_patches(const std::vector<char>& in_stencils);
  /// The stencils of the points a pose computes, copied contiguously in that order, and the
  /// refinement of those whose stencil is long. closure: number_points' (empty when the stencils
  /// are shared).
  void build_pose_stencils(const std::vector<char>& per_pose, const ControlStencils& closure);
  void build_slots(const BindTable& t, const std::vector<int>& vertex_patch,
                   const std::vector<char>& patch_in_stencils);
  void build_stencil_weights();
  /// offset_frames: bit k set computes pure frame k's offsets now (ensure_offsets numbering).
  void build_rest_frames(const float* rest_cage, const float* rest_skin, unsigned offset_frames);

  /// Limit position and first derivatives at a site.
  /// exact: in double from the patch's points even on a regular patch (the fallback rules, where
  /// derivatives nearly vanish and the float tensor product would cancel).
  __attribute__((always_inline)) void eval_limit(const VertexSite& site, const CageState& st,
                                                 float P[3], float Du[3], float Dv[3],
                                                 bool exact = false) const {
    const PatchInfo& pi = patches[site.patch];
    const int slot = regular_slot[site.patch];
    if (slot >= 0 && !exact) {
      float s, t;
      pi.patch_coords(site.u, site.v, s, t);
      float bs[4], ds[4], bt[4], dt[4];
      rules::bspline_basis(s, pi.boundary & 8, pi.boundary & 2, bs, ds);
      rules::bspline_basis(t, pi.boundary & 1, pi.boundary & 4, bt, dt);
      const v4sf Bs = {bs[0], bs[1], bs[2], bs[3]}, Ds = {ds[0], ds[1], ds[2], ds[3]};
      const v4sf Bt = {bt[0], bt[1], bt[2], bt[3]}, Dt = {dt[0], dt[1], dt[2], dt[3]};
      // Tensor product, one control point per 4-float vector (SSE on any x86-64).
      const v4sf_unaligned* x =
          reinterpret_cast<const v4sf_unaligned*>(&st.local_cvs[64 * static_cast<size_t>(slot)]);
      v4sf p = {0, 0, 0, 0}, du = p, dv = p;
      for (int i = 0; i < 4; ++i, x += 4) {
        const v4sf rp = Bs[0] * x[0] + Bs[1] * x[1] + Bs[2] * x[2] + Bs[3] * x[3];
        const v4sf rd = Ds[0] * x[0] + Ds[1] * x[1] + Ds[2] * x[2] + Ds[3] * x[3];
        p += Bt[i] * rp;
        du += Bt[i] * rd;
        dv += Dt[i] * rp;
      }
      const float* o = &st.origins[3 * static_cast<size_t>(slot)];
      for (int c = 0; c < 3; ++c) {
        P[c] = o[c] + p[c];
        Du[c] = du[c] * pi.scale;
        Dv[c] = dv[c] * pi.scale;
      }
      return;
    }
    ExactBasis b;
    exact_basis(site, st, b);
    b.evaluate(P, Du, Dv);
  }

  /// A site's limit basis on its patch, in double: weights of the position and its ptex
  /// derivatives over the patch's points (LimitSurfaceImpl::basis), the points on cage state `st`.
  struct ExactBasis {
    double wP[kMaxExactPoints], wDu[kMaxExactPoints], wDv[kMaxExactPoints];
    double x[kMaxExactPoints * 3];  ///< #count by 3 patch points
    int count = 0;

    /// Position and first derivatives: summed in double, then rounded to float.
    void evaluate(float P[3], float Du[3], float Dv[3]) const {
      double p[3] = {0, 0, 0}, du[3] = {0, 0, 0}, dv[3] = {0, 0, 0};
      for (int k = 0; k < count; ++k)
        for (int c = 0; c < 3; ++c) {
          p[c] += wP[k] * x[3 * k + c];
          du[c] += wDu[k] * x[3 * k + c];
          dv[c] += wDv[k] * x[3 * k + c];
        }
      for (int c = 0; c < 3; ++c) {
        P[c] = float(p[c]);
        Du[c] = float(du[c]);
        Dv[c] = float(dv[c]);
      }
    }
  };
  void exact_basis(const VertexSite& site, const CageState& st, ExactBasis& b) const;
};

/// Frames of one vertex on one cage state (limit and cage, with the fallbacks of frame.h).
struct VertexFrames {
  float Rl[3][3], xl[3];
  float Rc[3][3], xc[3];
};

/// Where a vertex's limit rotation comes from. Vanishing or parallel derivatives (an
/// extraordinary vertex, an infinitely sharp corner, a surface folding back on itself) are
/// evaluated nearer the ptex face centre, 1e-4 then 1e-2 of the way; where the centre lies on the
/// same fold (a face that folds along a diagonal, as faces with a repeated vertex do), at fixed
/// points of the vertex's patch (the centres of its four quarters); only then is the cage frame
/// used (frame.h's rule). Everything is evaluated on the vertex's own patch, so that only this
/// deformer's points are needed. The rule is chosen once, at the rest pose, with margins: the
/// first whose frame is well conditioned (kRestMaxConditioning: rounding of the patch's points
/// barely turns it, judged by rotation- and translation-invariant quantities) and defines a plane
/// (kRestMinSin2). A pose uses the vertex's rule, so a rigid motion of the cage moves its frame
/// rigidly; only a pose where that rule degenerates too (kMinSin2) goes further down the list.
enum LimitRule : uint8_t {
  kDirect = 0,
  kNearer4 = 1,
  kNearer2 = 2,
  kQuarter0 = 3,  ///< kQuarter0 + k: the centre of quarter k of the patch (k in 0..3)
  kCageRotation = kQuarter0 + 4,
};

/// The rule of a vertex, from the rest pose: the first well-conditioned one that defines a plane
/// with the rest margin (rules::kRestMaxConditioning, rules::kRestMinSin2).
uint8_t choose_limit_rule(const DeformerState& m, const VertexSite& site, const CageState& rest);

/// Whether a vertex's cage rotation is the sub-quad's Newell normal, from the rest pose: where its
/// bilinear derivatives define no plane with the rest margin (rules::kRestMinSin2), so that a rigid
/// motion, which changes their angle only by rounding, cannot switch between the two.
bool choose_cage_newell(const DeformerState& m, const VertexSite& site, const CageState& rest);

/// Both frames of a vertex on a cage state: the limit's by `rule` (then the rules after it, then
/// the cage frame), the cage's from its bilinear derivatives unless `newell` (then, or else, the
/// sub-quad's Newell normal, then the limit frame); the identity where nothing defines a plane.
void vertex_frames(const DeformerState& m, const VertexSite& site, const CageState& st, int rule,
                   bool newell, VertexFrames& f);

/// The scalar deform of one slot: everything the vectorised kernel defers (fractional rotation
/// weights, degenerate frames, irregular patches), with the same rules.
void deform_slot(const DeformerState& m, const CageState& st, const kernel::Inputs& in,
                 size_t slot);

}  // namespace ptf
