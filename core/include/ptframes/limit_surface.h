// ptframes — the Catmull-Clark limit surface of a cage, and the cage's own bilinear surface, both
// parameterized by OpenSubdiv's ptex faces: a quad is one ptex face; an n-gon is n ptex sub-quads
// with consecutive ids, sub-quad k having its (0,0) corner at the face's k-th vertex, u toward the
// next vertex and v toward the previous one, (1,1) at the face centre.
//
// A LimitSurface is built once per cage topology (OpenSubdiv Far adaptive patches, creases honoured
// up to their sharpness, exact evaluation around smooth interior extraordinary vertices and
// Gregory end caps at the other ones) and is immutable; evaluation
// is stateless over caller buffers of control points, so posed cages need no rebuild. It is the
// input of everything downstream, as in OpenSubdiv: LimitSurface::create, then ptf::bind
// (bind_table.h), then a Deformer of the table and the same surface (deformer.h).
#pragma once

#include <memory>
#include <mutex>
#include <vector>

#include "ptframes/cage.h"

namespace ptf {

struct LimitSurfaceOptions {
  /// Adaptive isolation depth of sharp features (1..10): a semi-sharp crease or corner of
  /// sharpness s is exact when the depth is >= ceil(s), so a cage with sharper ones isolates to
  /// ceil(s) (up to 10) whatever this says (OpenSubdiv's catmark_gregory_test7, creases of 9:
  /// 4.8e-5 of the diagonal off at 8).
  int isolation_level = 8;
  /// Isolation depth of smooth extraordinary vertices (1..isolation_level). The surface is
  /// evaluated exactly around every smooth extraordinary vertex of valence up to 64 whose ring
  /// has no crease or hole (inside, or on an open boundary under the crease rule: Stam's setting,
  /// by subdividing its ring, src/exact_patch.h), so this depth only decides how large those
  /// patches are, and where Gregory patches approximate the surface: infinitely sharp irregular
  /// features, valences above 64. A cage with neither and no valence above 16 (Blender's Suzanne,
  /// the body benchmark cage with its open boundaries, OpenSubdiv's car and pawn) is isolated
  /// around its extraordinary vertices only to depth 2, which separates them (a triangle's centre
  /// from its corners), whatever this says; above valence 16 (the UV sphere's poles) a skin on such
  /// a large exact patch would cost a deformer 4.3 times a regular vertex per frame, so the cage
  /// is isolated to depth 6, or this depth when shallower (at 6 a vertex near a pole costs what it
  /// does at 8). The exact surface is within 1e-12 of the diagonal of OpenSubdiv's exact
  /// limit points (uniform refinement and limit masks); OpenSubdiv's own Gregory patches at depth
  /// 10 (Bfr) are 2e-6 (cube) to 3e-4 (valence 16) of the diagonal off it within 2^-9 of such a
  /// vertex. Lower depths make binding cages with many Gregory patches cheaper (time and memory of
  /// OpenSubdiv's refinement and stencils grow about linearly with the depth). A cage with a dart
  /// (a vertex ending a single infinitely sharp edge) is isolated to 10 everywhere: OpenSubdiv
  /// isolates darts at this level, and their limit point needs the depth (catmark_inf_crease1:
  /// 1.7e-5 of the diagonal off at 8, 6e-6 at 9).
  int smooth_level = 8;

  /// Checks the settings: 1 <= smooth_level <= isolation_level <= 10; throws
  /// ptf::Error(OutOfRange) naming the level that is not. LimitSurface::create calls it.
  void validate() const;

  bool operator==(const LimitSurfaceOptions& o) const {
    return isolation_level == o.isolation_level && smooth_level == o.smooth_level;
  }
  bool operator!=(const LimitSurfaceOptions& o) const { return !(*this == o); }
};

/// A location on the surface: ptex face and (u,v) in [0,1]^2.
struct SurfaceLocation {
  int ptex_face = -1;
  double u = 0.0;
  double v = 0.0;
};

/// Position and derivatives of a surface at one location.
struct SurfaceSample {
  double P[3];    ///< position
  double Du[3];   ///< dP/du (in the ptex face's parameter)
  double Dv[3];   ///< dP/dv
  double Duu[3];  ///< second derivatives, only filled when requested
  double Duv[3];
  double Dvv[3];
};

/// The immutable limit surface of one cage topology. Its topology is validated by construction
/// (create() validates it), so what takes a surface (ptf::bind, Deformer) does not check it again.
/// Only create() makes one; the class is not meant to be derived from.
class LimitSurface {
 public:
  /// Builds the limit surface of a topology, after validating the topology (validate_topology)
  /// and the options (LimitSurfaceOptions::validate). Every call builds a new one; a host that
  /// binds many skins to one cage, or loads a file where several modifiers use one affector,
  /// shares them through a LimitSurfaceCache. The surface is immutable: share it across threads.
  ///   topology  the cage's connectivity and sharpness (copied into the surface)
  ///   options   isolation depths
  /// Throws ptf::Error on bad topology or options.
  static std::shared_ptr<const LimitSurface> create(const CageTopology& topology,
                                                    const LimitSurfaceOptions& options = {});
  LimitSurface(const LimitSurface&) = delete;
  LimitSurface& operator=(const LimitSurface&) = delete;

  const CageTopology& topology() const;
  const LimitSurfaceOptions& options() const;

  int ptex_face_count() const;
  /// First ptex id of cage face f (a quad has one, an n-gon n consecutive ones).
  ///   f  in [0, topology().face_count()), else ptf::Error(OutOfRange)
  int first_ptex_of_face(int f) const;
  /// Cage face that ptex face p belongs to.
  ///   p  in [0, ptex_face_count()), else ptf::Error(OutOfRange) (as for every accessor below
  ///      that takes a ptex face)
  int face_of_ptex(int p) const;

  /// Number of control points: the cage vertices, the refined vertices, OpenSubdiv's local points,
  /// then the points the exact evaluation near extraordinary vertices starts from.
  int control_point_count() const;

  /// Computes all control points from cage positions (the local points are linear combinations).
  ///   cage_P  #V*3 cage positions
  ///   out     control_point_count()*3 values
  void compute_control_points(const float* cage_P, double* out) const;
  void compute_control_points(const float* cage_P, float* out) const;

  /// Evaluates the limit surface at a location. `second` also fills the second derivatives.
  ///   control_points  control_point_count()*3 values from compute_control_points
  void evaluate(const double* control_points, const SurfaceLocation& at, SurfaceSample& out,
                bool second = false) const;

  /// The cage's bilinear surface at a location: the ptex sub-quad spanned by its four corners
  /// (for an n-gon: vertex, next edge midpoint, centre, previous edge midpoint). Second derivatives
  /// are not filled.
  ///   cage_P  #V*3 cage positions
  void evaluate_cage(const float* cage_P, const SurfaceLocation& at, SurfaceSample& out) const;

  /// The four corners of ptex face p on the cage, in ptex order ((0,0), (1,0), (1,1), (0,1)).
  ///   cage_P   #V*3 cage positions
  ///   p        ptex face, in [0, ptex_face_count())
  ///   corners  receives the four corners
  void cage_quad_corners(const float* cage_P, int p, double corners[4][3]) const;

  /// Ptex neighbour across edge e of ptex face p (edge 0: v=0, 1: u=1, 2: v=1, 3: u=0), or -1 on
  /// a boundary or where the neighbour has no surface.
  ///   e  in [0, 3], else ptf::Error(OutOfRange)
  int ptex_neighbor(int p, int e) const;
  /// Whether ptex face p has a limit surface: not on a hole face, nor (with
  /// BoundaryInterpolation::None) on a face at a boundary. Only those are evaluated or bound to.
  bool has_surface(int p) const;

 protected:
  // The data lives in the internal class that create() builds (src/limit_surface_impl.h).
  LimitSurface() = default;
  ~LimitSurface() = default;
};

/// Limit surfaces shared by topology and options, owned by the host (OpenSubdiv Bfr's
/// SurfaceFactoryCache model; nothing is cached behind the host's back): binding many skins to
/// one cage, or loading a file where several modifiers use one affector, builds the surface once.
/// The cache holds its surfaces weakly: one is shared while someone holds it (a Deformer, the
/// caller) and never kept alive by the cache. Thread-safe; the surfaces outlive it.
class LimitSurfaceCache {
 public:
  LimitSurfaceCache() = default;
  LimitSurfaceCache(const LimitSurfaceCache&) = delete;
  LimitSurfaceCache& operator=(const LimitSurfaceCache&) = delete;

  /// The surface of a topology: a live one of exactly this topology and these options that this
  /// cache handed out, else a new one (LimitSurface::create, which validates), then shared. Two
  /// threads asking for the same new surface at once both get the one that was stored first.
  ///   topology  the cage's connectivity and sharpness
  ///   options   isolation depths
  /// Throws ptf::Error as LimitSurface::create does.
  std::shared_ptr<const LimitSurface> get(const CageTopology& topology,
                                          const LimitSurfaceOptions& options = {});

  /// How many of the surfaces it handed out are alive.
  size_t live_count() const;

 private:
  /// A live surface of exactly this topology and these options, or null; forgets dead entries.
  /// Called with mutex_ held.
  std::shared_ptr<const LimitSurface> find(const CageTopology& topology,
                                           const LimitSurfaceOptions& options);
  mutable std::mutex mutex_;
  /// One per affector in use, so a list.
  std::vector<std::weak_ptr<const LimitSurface>> surfaces_;
};

}  // namespace ptf
