// An independent limit-surface evaluation for tests: OpenSubdiv's Bfr, which evaluates each base
// face on its own (no Far patch table, no isolation shared with limit_surface.cpp), over a refiner
// built here from the cage's topology and rules.
#pragma once

#include <opensubdiv/bfr/refinerSurfaceFactory.h>
#include <opensubdiv/bfr/surface.h>
#include <opensubdiv/far/topologyRefiner.h>

#include <memory>
#include <vector>

#include "ptframes/cage.h"

namespace ptf::test {

/// An OpenSubdiv refiner of a cage topology, built independently of limit_surface.cpp from the
/// options OpenSubdiv documents for each rule (boundary interpolation, crease method, triangle
/// subdivision, creases, corners, holes). Null where OpenSubdiv refuses the topology.
std::unique_ptr<OpenSubdiv::Far::TopologyRefiner> reference_refiner(const CageTopology& t);

/// Limit points by Bfr, approximating irregular regions to depth `smooth` (smooth features) and
/// `sharp` (creases, corners), 1..10.
class BfrReference {
 public:
  BfrReference(const Cage& cage, int smooth, int sharp);
  ~BfrReference();

  /// Whether base face f has a limit surface (not a hole, not a boundary face under
  /// BoundaryInterpolation::None).
  bool has_surface(int f) const;

  /// Limit position at ptex sub-face `sub` (0 for quads) of base face f, at the ptex face's (u,v)
  /// in [0,1]^2. Face f must have a surface.
  ///   out  3 doubles
  void evaluate(int f, int sub, double u, double v, double out[3]) const;

 private:
  Cage cage_;
  std::unique_ptr<OpenSubdiv::Far::TopologyRefiner> refiner_;
  std::unique_ptr<OpenSubdiv::Bfr::RefinerSurfaceFactory<>> factory_;
  std::vector<double> P_;
  // The last face evaluated, reused by consecutive calls on it (not thread-safe).
  mutable int face_ = -1;
  mutable std::unique_ptr<OpenSubdiv::Bfr::Surface<double>> surface_;
  mutable std::vector<double> patch_points_;
};

/// Exact limit points at the cage's vertices, edge midpoints and face centres: OpenSubdiv's limit
/// masks (Far::PrimvarRefiner::Limit) on a uniform refinement deep enough that every semi-sharp
/// crease and corner has decayed to smooth (ceil of the largest finite sharpness, plus one), so
/// no patch approximation is involved. In ptex terms: a quad's corners are its vertices, its
/// (0.5, 0) edge midpoints and (0.5, 0.5) its centre; an n-gon sub-face k has vertex k at (0, 0),
/// the midpoint of edge (k, k+1) at (1, 0), the centre at (1, 1).
class ExactLimitPoints {
 public:
  /// min_level: refine at least this deep (every last-level vertex's limit point is exact).
  explicit ExactLimitPoints(const Cage& cage, int min_level = 0);
  int level() const { return level_; }
  /// The limit points of every vertex of the last level (#vertices by 3).
  const std::vector<double>& all() const { return limit_; }
  const double* vertex(int v) const { return &limit_[3 * static_cast<size_t>(vertex_[v])]; }
  const double* face_centre(int f) const { return &limit_[3 * static_cast<size_t>(face_[f])]; }
  /// The midpoint of the cage edge between vertices a and b (must exist).
  const double* edge_midpoint(int a, int b) const;

 private:
  std::unique_ptr<OpenSubdiv::Far::TopologyRefiner> refiner_;
  int level_ = 0;
  std::vector<double> limit_;              // 3 per vertex of the last level
  std::vector<int> vertex_, face_, edge_;  // last-level descendant of each base component
};

}  // namespace ptf::test
