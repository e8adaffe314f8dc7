// The projection of a point onto the limit surface (internal, not installed): from the
// closest-point index's start locations (closest_point_index.h), box-constrained Newton iterations
// on each ptex face (exact Hessian from second derivatives, Gauss-Newton where it is not positive
// definite, backtracking line search), continued into the neighbouring ptex face when the minimum
// sits on a border with the gradient pointing out.
#pragma once

#include <cmath>

#include "closest_point_index.h"
#include "ptframes/limit_surface.h"

namespace ptf {

/// A local minimum of the distance to the limit surface.
struct LocalMin {
  SurfaceLocation at;
  double f = INFINITY;      ///< half squared distance
  int exit_edge = -1;       ///< ptex edge the minimum would continue across, -1 when interior
  double P[3] = {0, 0, 0};  ///< the limit point at `at`
};

/// The closest limit point to x: the best local minimum over the starts (nearest first; a start
/// whose region cannot beat the best distance found, or in a face already searched, is skipped).
/// Among minima equal up to rounding the lower ptex face wins, whatever the order of the search.
///   cp              #control points by 3, LimitSurface::compute_control_points
///   x               the query point
///   max_iterations  Newton iterations per ptex face
/// f is infinite when no start reached a finite point.
LocalMin closest_point(const LimitSurface& surface, const double* cp, const double x[3],
                       const Starts& starts, int max_iterations);

}  // namespace ptf
