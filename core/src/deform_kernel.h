// The vectorised part of the deform kernel (internal, not installed): eight skin vertices of one
// regular (bicubic B-spline) patch at a time, structure of arrays, fused from the patch evaluation
// to the written position. The Deformer owns the layout (deformer_layout.cpp) and runs everything
// the kernel hands back (fractional rotation weights, degenerate frames, irregular patches)
// through the per-vertex path (deformer_scalar.cpp).
//
// The kernel is compiled three times from deform_kernel.inc: for the baseline ISA, for x86-64-v3
// (AVX2 + FMA) and for x86-64-v4 (AVX-512, which also runs two groups of one patch as one
// sixteen-lane pair); kernel_for_this_cpu picks one per process at first use. Every vertex is
// computed by the same instructions whatever the thread count, so results are bit-identical across
// thread counts on one machine (not across ISAs: FMA rounds differently).
#pragma once

#include <cstddef>
#include <cstdint>

namespace ptf::kernel {

/// Vertices per group (one SIMD register of floats on AVX2).
constexpr int kLanes = 8;

/// One regular or irregular patch, as the kernel needs it.
struct Patch {
  float u0 = 0, v0 = 0;  ///< patch origin in ptex parameters
  float scale = 1;       ///< patch parameter per ptex parameter
  int boundary = 0;      ///< PatchParam boundary mask (phantom rows folded into the basis)
  int regular = -1;      ///< block of the patch in Pose::local_cvs; -1: irregular (scalar path)
  int quad = -1;         ///< its ptex face's cage sub-quad: index into Pose::corners
};

/// Up to kLanes skin vertices occupying slots [kLanes*g, kLanes*g + count): all on one patch
/// (its control points are shared by the lanes), or, for the vertices left over by a patch's
/// full groups, on several (patch = -1: each lane gathers its own), or (stencil >= 0) all in one
/// ptex face with their limit position and derivatives as precomputed weights over cage vertices.
struct Group {
  int patch = 0;
  int count = 0;
  int stencil = -1;  ///< index into Layout::stencil_groups, -1: evaluated from patch points
};

/// The limit stencils of one group: for each lane, P, Du and Dv as weighted sums over the same
/// cage vertices support[0..size), taken relative to support[0] (the weights of support[0] are
/// implied, so only size - 1 triplets are stored): P = X0 + sum_j wP_j (X_j - X0), and likewise
/// Du, Dv with their weights (which sum to zero). Relative coordinates keep the derivatives exact
/// in float near extraordinary vertices, where patches are tiny.
struct StencilGroup {
  int quad = -1;          ///< the cage sub-quad of every lane's ptex face (Pose::corners); -1:
                          ///< lanes on several ptex faces, each lane's from its patch (Patch::quad)
  int support_begin = 0;  ///< into Layout::support_vertex
  int size = 0;           ///< support vertices (>= 1)
  size_t weights = 0;     ///< into Layout::stencil_weights: (size - 1) * 3 * kLanes floats, per
                          ///< support vertex j >= 1: wP[kLanes], wDu[kLanes], wDv[kLanes]
};

/// Rest frames, one plane of floats per component (plane p at rest + p * stride).
enum RestPlane { kQl = 0, kXl = 4, kQc = 7, kXc = 11, kRestPlanes = 14 };
/// Offsets of the bind-time skin in the pure rest frames, R_r^T (skin - x_t) for rotation r and
/// translation t each from the limit (L) or the cage (C), three planes (x, y, z) each. With
/// offsets measured from the bind-time skin they are constant, and for r in {0, 1} the offset of
/// any t is their lerp in t: the per-frame kernel then reads 12 bytes instead of a rest
/// quaternion, rest origin and skin position.
enum OffsetPlane { kOffLL = 0, kOffLC = 3, kOffCL = 6, kOffCC = 9, kOffsetPlanes = 12 };

/// The immutable layout of a binding (built once by the Deformer).
struct Layout {
  const Group* groups = nullptr;
  const Patch* patches = nullptr;
  const int32_t* vertex =
      nullptr;  ///< #slots skin vertex of each slot (padding: a copy of a valid one)
  const int32_t* slot_patch = nullptr;  ///< #slots patch of each slot
  const float* u = nullptr;             ///< #slots ptex parameters
  const float* v = nullptr;
  const float* rest = nullptr;          ///< kRestPlanes planes of #slots floats
  const float* bind_offsets = nullptr;  ///< kOffsetPlanes planes of #slots floats
  size_t stride = 0;                    ///< #slots
  const StencilGroup* stencil_groups = nullptr;
  const int32_t* support_vertex = nullptr;  ///< cage vertices of the stencil groups' supports
  const float* stencil_weights = nullptr;
  /// #groups: bit l set where lane l takes its limit rotation by a fallback rule chosen at rest
  /// (deformer_state.h, LimitRule): such lanes go to the scalar path whenever they need it.
  const uint8_t* group_nondirect = nullptr;
  /// #groups: bit l set where lane l's cage rotation is the sub-quad's Newell normal by the rule
  /// chosen at rest (its bilinear derivatives define no plane there): deferred likewise.
  const uint8_t* group_cage_newell = nullptr;
};

/// One cage pose, prepared once per deform (cost proportional to the cage).
struct Pose {
  const float* local_cvs =
      nullptr;  ///< #regular*64: 16 control points (x,y,z,0) relative to the origin
  const float* origins = nullptr;  ///< #regular*3
  /// #quads*12 cage sub-quads of the ptex faces the skin reads, block by block
  /// (DeformerState::quad_ptex): corner 0, then the offsets of corners 1, 2, 3 from it
  const float* corners = nullptr;
  const float* cage = nullptr;  ///< #V*3 cage positions (read by the stencil groups)
};

/// Per-call inputs, indexed by skin vertex.
struct Inputs {
  const float* skin = nullptr;        ///< #N*3 input positions
  const float* offset_src = nullptr;  ///< #N*3 positions the offsets are measured from
  bool offsets_from_bind = false;  ///< offset_src is the bind-time skin: Layout::bind_offsets apply
  const float* translation = nullptr;  ///< #N t, or null: uniform_translation
  const float* rotation = nullptr;     ///< #N r, or null: uniform_rotation
  float uniform_translation = 0, uniform_rotation = 0;
  const float* influence = nullptr;  ///< #N or null (1)
  float strength = 1;
  float* out = nullptr;  ///< #N*3, may alias skin / offset_src
};

/// Frames of the slots of a group, both the limit's and the cage's, for the rest pose.
struct GroupFrames {
  float Rl[9][kLanes], xl[3][kLanes];  ///< row-major R[r][c] at index 3r+c
  float Rc[9][kLanes], xc[3][kLanes];
  uint32_t limit_ok = 0,
           cage_ok = 0;  ///< lane bit set: the frame came from non-degenerate derivatives
};

/// Deforms groups [g0, g1), g0 even and g1 even or the group count (a kernel may run groups 2k
/// and 2k + 1 together: the split between calls must not part them). Lanes it cannot finish
/// (irregular patch, fractional rotation weight, a needed frame with degenerate derivatives) are
/// left unwritten and their slots appended to `deferred`; returns how many were appended (at most
/// kLanes * (g1 - g0)).
using DeformFn = size_t (*)(const Layout&, const Pose&, const Inputs&, size_t g0, size_t g1,
                            int32_t* deferred);
/// Frames of the regular groups in [g0, g1) into frames[g - g0] (irregular groups untouched);
/// g0, g1 as for DeformFn.
using FramesFn = void (*)(const Layout&, const Pose&, size_t g0, size_t g1, GroupFrames* frames);

/// The control points of regular patch slots [s0, s1) relative to each one's first point, in
/// float (Pose::local_cvs and Pose::origins): points16 holds 16 control point indices into cp
/// (#points by 4 doubles: x, y, z, 0) per slot. The same arithmetic in every build (a double
/// difference, then rounded), so the same floats; the vector builds do four coordinates at once.
using LocalPointsFn = void (*)(const double* cp, const int32_t* points16, size_t s0, size_t s1,
                               float* local_cvs, float* origins);

/// Lane bit l set where Du, Dv of lane l define a plane by the kernel's own copy of the
/// degenerate-derivative rule (frames built from them are used, not deferred). Only tests call it:
/// they check it against rules::derivatives_define_plane at the thresholds.
using PlaneFn = uint32_t (*)(const float Du[3][kLanes], const float Dv[3][kLanes]);

/// acc[row[e] * 3 kLanes + m] += w[m] * weight[e] for m < 3 kLanes and e < n, in order: the
/// weights of a stencil group's lanes over one patch point (w: P, Du, Dv per lane) carried to the
/// support rows of the point's stencil entries (DeformerState::build_stencil_weights). Rows may
/// repeat. The same sums in every build but for fused multiply-adds in the vector builds (within
/// a rounding of the double, far below the float the weights are stored in); 3 kLanes doubles per
/// entry are most of a Deformer build near high-valence vertices (the UV sphere at 40k: 1.2M
/// entries), which the baseline build does two at a time.
using StencilRowsFn = void (*)(const double* w, const double* weight, const int32_t* row, int n,
                               double* acc);

struct Kernel {
  DeformFn deform;
  FramesFn frames;
  PlaneFn planes;
  LocalPointsFn local_points;
  StencilRowsFn stencil_rows;
  const char* isa;
};

namespace baseline {
extern const Kernel kernel;
}
namespace x86_64_v3 {
extern const Kernel kernel;
}
namespace x86_64_v4 {
extern const Kernel kernel;
}

/// The kernel for this CPU: x86-64-v4 with AVX-512 (F, VL, BW, DQ), else x86-64-v3 with AVX2 and
/// FMA, else baseline. PTF_KERNEL=x86-64-v3 or PTF_KERNEL=baseline in the environment caps it.
const Kernel& kernel_for_this_cpu();

}  // namespace ptf::kernel
