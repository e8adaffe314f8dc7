// The closest-point index of a limit surface (internal, not installed): every ptex face
// tessellated into a (rate+1)^2 grid of cells, each with two triangles and how far the surface
// strays from them (the cell's sagitta). Tiles of up to 2 x 2 cells of one ptex face sit in an
// Embree scene, each bounded by its cells' triangles grown by their sagittas, and a visit measures
// a tile's eight triangles at once (closest_points_on_triangles). A point query gives a skin
// vertex its start locations for the projection onto the surface (limit_projection.h): one per
// ptex face whose triangles could hide the closest surface point.
#pragma once

#include <embree3/rtcore.h>

#include <cmath>
#include <memory>
#include <vector>

#include "closest_point.h"
#include "ptframes/limit_surface.h"

namespace ptf {

/// Up to this many ptex faces are refined per skin vertex (those whose tessellation could hide
/// the closest point, nearest first).
constexpr int kMaxStarts = 6;

/// Start locations of one query point, nearest first.
struct Starts {
  SurfaceLocation at[kMaxStarts];
  double lower_bound[kMaxStarts];  ///< no surface point of that face region is closer than this
  int count = 0;
};

class ClosestPointIndex {
 public:
  /// Builds the index of `surface` posed by its control points.
  ///   surface  the limit surface (holes have no surface: their cells are left out)
  ///   cp       #control points by 3, LimitSurface::compute_control_points
  ///   rate     grid cells per ptex face edge, >= 1
  /// Throws Error(ResourceLimit) when Embree cannot build it (nothing leaks).
  ClosestPointIndex(const LimitSurface& surface, const double* cp, int rate);

  /// Bytes the index holds per ptex face at `rate` (bind's memory estimate).
  static size_t bytes_per_ptex(int rate);

  /// Start locations for a query point x: in every ptex face whose triangles could hold the
  /// closest surface point (triangle distance - sagitta below the best triangle distance +
  /// sagitta), the nearest triangle point, nearest faces first; at least one.
  ///   near     a limit point (a neighbour's closest point) at `near_at`: the query starts with
  ///            the radius it implies instead of an unbounded one, which spares the BVH traversal
  ///            most cells (null: unbounded)
  Starts starts(const double x[3], const double* near = nullptr,
                const SurfaceLocation& near_at = {}) const;

 private:
  struct Candidate {
    int prim;
    double w[3];
    double d;
    float sagitta;
  };
  struct Query {
    const ClosestPointIndex* self = nullptr;
    const double* x = nullptr;
    float xf[3] = {};            // x in float, as the tiles measure it
    double slack = 0;            // bound on a float distance's rounding error (tile_candidates)
    Candidate cand[kMaxStarts];  // best triangle per ptex face
    int count = 0;
    double best_upper = INFINITY;  // an upper bound of the distance to the surface
    unsigned seen_tile = ~0u;      // the tile visited before the traversal (none: ~0u)
  };
  /// A tile's triangles (padded with copies of its first) and what a visit needs of them.
  struct Tile {
    detail::TriangleLanes lanes;
    float sagitta[detail::TriangleLanes::kLanes];  ///< of each triangle's cell
    unsigned prim[detail::TriangleLanes::kLanes];  ///< triangle index (two per cell)
    /// Per lane: measured in double (closest_point_on_triangle) instead, its triangle too thin
    /// for the float test's rounding.
    unsigned char in_double[detail::TriangleLanes::kLanes];
    /// Its triangles grown by their sagittas (and a float's rounding): the BVH's bounds, made in
    /// build_tiles' parallel loop (Embree asks for them one primitive at a time).
    float lower[3], upper[3];
  };
  struct ReleaseDevice {
    void operator()(RTCDevice d) const { rtcReleaseDevice(d); }
  };
  struct ReleaseScene {
    void operator()(RTCScene s) const { rtcReleaseScene(s); }
  };

  void tessellate(const LimitSurface& surface, const double* cp);
  void build_tiles();
  void build_scene();
  unsigned tile_at(const SurfaceLocation& at) const;
  SurfaceLocation location_of(const Candidate& c) const;
  static void tile_bounds(const RTCBoundsFunctionArguments* args);
  static float radius_for(double best_upper);
  static bool visit(RTCPointQueryFunctionArguments* args);
  static void visit_tile(Query& q, unsigned tile);
  static void consider(Query& q, unsigned prim);
  static void keep(Query& q, const Candidate& cand);

  int rate_;
  int tile_row_;  ///< tiles per ptex face edge: ceil(rate / 2)
  std::vector<float> verts_;
  std::vector<unsigned> tris_;
  std::vector<float> sagitta_;  ///< per grid cell
  std::vector<Tile> tiles_;     ///< tile_row_^2 per ptex face, row by row
  float extent_ = 0;            ///< the largest coordinate magnitude of the tessellation
  std::vector<char> surface_;   ///< per ptex face: has a limit surface (not a hole)
  int first_surface_ = 0;       ///< first ptex face with a surface
  std::unique_ptr<RTCDeviceTy, ReleaseDevice> device_;
  std::unique_ptr<RTCSceneTy, ReleaseScene> scene_;
};

}  // namespace ptf
