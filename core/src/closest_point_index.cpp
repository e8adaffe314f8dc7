// The closest-point index (closest_point_index.h): the tessellation, its cells' sagittas, the
// Embree scene and the point query that turns its nearest triangles into start locations.
#include "closest_point_index.h"

#include <tbb/parallel_for.h>

#include <algorithm>
#include <cmath>

#include "closest_point.h"
#include "limit_surface_impl.h"
#include "ptframes/error.h"
#include "scalar_rules.h"
#include "vec.h"

namespace ptf {

ClosestPointIndex::ClosestPointIndex(const LimitSurface& surface, const double* cp, int rate)
    : rate_(rate), tile_row_((rate + 1) / 2) {
  tessellate(surface, cp);
  build_tiles();
  build_scene();
}

size_t ClosestPointIndex::bytes_per_ptex(int rate) {
  const size_t r = static_cast<size_t>(rate), tiles = (r + 1) / 2;
  return (r + 1) * (r + 1) * 3 * sizeof(float) + r * r * (6 * sizeof(unsigned) + sizeof(float)) +
         tiles * tiles * sizeof(Tile);
}

void ClosestPointIndex::tessellate(const LimitSurface& surface, const double* cp) {
  const int rate = rate_;
  const int nptex = surface.ptex_face_count();
  const int row = rate + 1;
  const size_t nverts = static_cast<size_t>(nptex) * row * row;
  verts_.resize(3 * nverts);
  tris_.resize(static_cast<size_t>(nptex) * rate * rate * 2 * 3);
  sagitta_.resize(static_cast<size_t>(nptex) * rate * rate);
  surface_.resize(static_cast<size_t>(nptex));
  for (int p = 0; p < nptex; ++p) surface_[static_cast<size_t>(p)] = surface.has_surface(p);
  first_surface_ =
      static_cast<int>(std::find(surface_.begin(), surface_.end(), 1) - surface_.begin());
  tbb::parallel_for(0, nptex, [&](int p) {
    // A hole has no surface: its cells stay out of the index (cell_bounds gives them empty
    // bounds, which Embree skips).
    if (!surface_[static_cast<size_t>(p)]) return;
    // The limit on a grid of half cells: the even points are the tessellation's vertices, the
    // odd ones the cell centres and edge midpoints that bound each cell's sagitta.
    const int fine = 2 * rate + 1;
    std::vector<double> half(3 * static_cast<size_t>(fine) * fine);
    if (!surface_impl(surface).regular_grid(cp, p, fine, half.data())) {
      SurfaceSample s;
      for (int j = 0; j < fine; ++j)
        for (int i = 0; i < fine; ++i) {
          surface.evaluate(cp, {p, double(i) / (2 * rate), double(j) / (2 * rate)}, s);
          for (int c = 0; c < 3; ++c) half[3 * (static_cast<size_t>(j) * fine + i) + c] = s.P[c];
        }
    }
    float* grid = &verts_[3 * static_cast<size_t>(p) * row * row];
    for (int j = 0; j < row; ++j)
      for (int i = 0; i < row; ++i)
        for (int c = 0; c < 3; ++c)
          grid[3 * (j * row + i) + c] =
              float(half[3 * (static_cast<size_t>(2 * j) * fine + 2 * static_cast<size_t>(i)) + c]);
    unsigned* t = &tris_[static_cast<size_t>(p) * rate * rate * 6];
    const unsigned base = static_cast<unsigned>(p) * row * row;
    for (int j = 0; j < rate; ++j)
      for (int i = 0; i < rate; ++i) {
        const unsigned v00 = base + j * row + i, v10 = v00 + 1, v01 = v00 + row, v11 = v01 + 1;
        *t++ = v00;
        *t++ = v10;
        *t++ = v11;
        *t++ = v00;
        *t++ = v11;
        *t++ = v01;
        // The sagitta: twice the largest distance, at the cell's centre and edge midpoints,
        // between the surface and the cell's two triangles (the centre against their shared
        // diagonal). Half of it already misses closest points (Suzanne at 40k: 8 vertices); the
        // bound before, 2 sqrt(3) times the largest coordinate deviation from the bilinear cell,
        // was up to 1.7 times looser: Suzanne's 40k vertices ran 1.71 starts each against 1.59,
        // and its search took 8 % longer.
        double q[4][3];
        const int corner[4] = {j * row + i, j * row + i + 1, (j + 1) * row + i + 1,
                               (j + 1) * row + i};
        for (int k = 0; k < 4; ++k)
          for (int c = 0; c < 3; ++c) q[k][c] = grid[3 * corner[k] + c];
        double dev = 0;
        const double mids[5][2] = {{0.5, 0.5}, {0.5, 0}, {0.5, 1}, {0, 0.5}, {1, 0.5}};
        for (const auto& m : mids) {
          const int row_j = 2 * j + int(2 * m[1]);
          const double* P = &half[3 * (static_cast<size_t>(row_j) * fine +
                                       static_cast<size_t>(2 * i + int(2 * m[0])))];
          double on_triangles[3];  // on an edge the triangles are the bilinear cell
          if (m[0] == 0.5 && m[1] == 0.5)
            for (int c = 0; c < 3; ++c) on_triangles[c] = 0.5 * (q[0][c] + q[2][c]);
          else
            rules::bilinear(q[0], q[1], q[2], q[3], m[0], m[1], on_triangles);
          dev = std::max(dev, std::sqrt(detail::distance_squared3(P, on_triangles)));
        }
        sagitta_[static_cast<size_t>(p) * rate * rate + static_cast<size_t>(j * rate + i)] =
            float(2.0 * dev);
      }
  });
}

void ClosestPointIndex::build_tiles() {
  const int nptex = static_cast<int>(surface_.size());
  extent_ = 0;
  for (const float x : verts_)
    if (std::isfinite(x)) extent_ = std::max(extent_, std::abs(x));
  tiles_.resize(static_cast<size_t>(nptex) * tile_row_ * tile_row_);
  tbb::parallel_for(0, nptex, [&](int p) {
    for (int tj = 0; tj < tile_row_; ++tj)
      for (int ti = 0; ti < tile_row_; ++ti) {
        Tile& T = tiles_[(static_cast<size_t>(p) * tile_row_ + tj) * tile_row_ + ti];
        float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
        // Lane `lane` measures triangle `prim`; the tile's bounds grow by it.
        auto set_lane = [&](int lane, unsigned prim) {
          const unsigned cell = prim / 2;
          const unsigned* t = &tris_[3 * static_cast<size_t>(prim)];
          const float* a = &verts_[3 * static_cast<size_t>(t[0])];
          const float* b = &verts_[3 * static_cast<size_t>(t[1])];
          const float* c = &verts_[3 * static_cast<size_t>(t[2])];
          T.lanes.set(lane, a, b, c);
          T.prim[lane] = prim;
          // The float test's rounding grows as 1 / sin^2 of the triangle's smallest angle (its
          // barycentric weights divide by twice the area squared): where that passes 1000, or the
          // corners are not finite, the lane is measured in double instead. Elsewhere the weights
          // are off by at most about 1e-4 of the longest edge, which the lane's sagitta absorbs.
          double e[3][3];
          for (int m = 0; m < 3; ++m) {
            e[0][m] = double(b[m]) - a[m];
            e[1][m] = double(c[m]) - a[m];
            e[2][m] = double(c[m]) - b[m];
          }
          double n[3];
          detail::cross3(e[0], e[1], n);
          const double l0 = detail::dot3(e[0], e[0]), l1 = detail::dot3(e[1], e[1]),
                       l2 = detail::dot3(e[2], e[2]);
          const double widest = std::max({l0 * l1, l0 * l2, l1 * l2});
          const bool finite = std::isfinite(widest);
          T.in_double[lane] = !finite || !(detail::dot3(n, n) > 1e-3 * widest);
          const double longest = finite ? std::sqrt(std::max({l0, l1, l2})) : 0.0;
          T.sagitta[lane] = float(double(sagitta_[cell]) + 1e-4 * longest);
          const float grow = sagitta_[cell];
          for (const float* x : {a, b, c})
            for (int m = 0; m < 3; ++m) {
              lo[m] = std::min(lo[m], x[m] - grow);
              hi[m] = std::max(hi[m], x[m] + grow);
            }
        };
        int lane = 0;
        for (int j = 2 * tj; j < std::min(rate_, 2 * tj + 2); ++j)
          for (int i = 2 * ti; i < std::min(rate_, 2 * ti + 2); ++i)
            for (unsigned k = 0; k < 2; ++k)
              set_lane(lane++, 2 * static_cast<unsigned>((p * rate_ + j) * rate_ + i) + k);
        // Padding: copies of the first triangle (the same candidate again changes nothing, nor do
        // the bounds).
        for (int l = lane; l < detail::TriangleLanes::kLanes; ++l) set_lane(l, T.prim[0]);
        for (int m = 0; m < 3; ++m) {
          const float pad = 1e-6f * (std::abs(lo[m]) + std::abs(hi[m])) + 1e-30f;
          T.lower[m] = lo[m] - pad;
          T.upper[m] = hi[m] + pad;
        }
      }
  });
}

void ClosestPointIndex::build_scene() {
  // Owned from creation: a throw below releases what was made (the geometry is the scene's once
  // attached).
  device_.reset(rtcNewDevice("verbose=0"));
  if (!device_) throw Error(ErrorCode::ResourceLimit, "Embree device could not be created");
  scene_.reset(rtcNewScene(device_.get()));
  if (!scene_) throw Error(ErrorCode::ResourceLimit, "Embree scene could not be created");
  // One user primitive per tile, bounded by its triangles grown by their own cells' sagittas: a
  // query then reaches only tiles that could hold a closer surface point, instead of every
  // triangle within the largest sagitta of the whole cage (on a creased, irregular cage the
  // largest is 8x the median and as long as a cell). Tiles rather than cells: a visit measures
  // eight triangles in one pass, and a query visits fewer primitives. Per cell, the UV sphere's
  // 40k skin visited 7.3 cells per query, and the 4 % of queries near its valence-64 poles 64 to
  // 256 (the 64 faces there all meet at the pole point) at 25k cycles each, a quarter of the
  // search: with tiles the bind's search took 20.3 instead of 25.2 ms (body 18.0 against 19.2).
  RTCGeometry geom = rtcNewGeometry(device_.get(), RTC_GEOMETRY_TYPE_USER);
  if (!geom) throw Error(ErrorCode::ResourceLimit, "Embree geometry could not be created");
  // The Morton-code builder: 0.7 ms for the UV sphere's 9k cells at rate 2 where the default SAH
  // builder took 2.3 to 6 ms (a third of a 10k skin's search); the queries find the same closest
  // points (to 1e-14 on the body, the UV sphere and Suzanne at 40k) 3 to 10 % sooner.
  rtcSetSceneBuildQuality(scene_.get(), RTC_BUILD_QUALITY_LOW);
  rtcSetGeometryBuildQuality(geom, RTC_BUILD_QUALITY_LOW);
  rtcSetGeometryUserPrimitiveCount(geom, static_cast<unsigned>(tiles_.size()));
  rtcSetGeometryUserData(geom, this);
  rtcSetGeometryBoundsFunction(geom, &ClosestPointIndex::tile_bounds, this);
  rtcSetGeometryIntersectFunction(geom, [](const RTCIntersectFunctionNArguments*) {});
  rtcSetGeometryOccludedFunction(geom, [](const RTCOccludedFunctionNArguments*) {});
  rtcCommitGeometry(geom);
  rtcAttachGeometry(scene_.get(), geom);
  rtcReleaseGeometry(geom);
  rtcCommitScene(scene_.get());
  if (rtcGetDeviceError(device_.get()) != RTC_ERROR_NONE)
    throw Error(ErrorCode::ResourceLimit, "Embree could not build the closest-point index");
}

/// The tile holding a location.
unsigned ClosestPointIndex::tile_at(const SurfaceLocation& at) const {
  const int i = std::clamp(static_cast<int>(at.u * rate_), 0, rate_ - 1);
  const int j = std::clamp(static_cast<int>(at.v * rate_), 0, rate_ - 1);
  return static_cast<unsigned>((at.ptex_face * tile_row_ + j / 2) * tile_row_ + i / 2);
}

Starts ClosestPointIndex::starts(const double x[3], const double* near,
                                 const SurfaceLocation& near_at) const {
  Query q;
  q.self = this;
  q.x = x;
  for (int k = 0; k < 3; ++k) q.xf[k] = float(x[k]);
  // x's rounding to float and the tiles' float arithmetic (closest_points_on_triangles): a few
  // units in the last place of the coordinates involved.
  q.slack = 4e-7 * (std::max({std::abs(x[0]), std::abs(x[1]), std::abs(x[2])}) + extent_);
  RTCPointQuery pq;
  pq.x = float(x[0]);
  pq.y = float(x[1]);
  pq.z = float(x[2]);
  pq.time = 0.0f;
  // A candidate that can matter (distance - its sagitta <= best_upper) has its grown cell bounds
  // within best_upper of x, so the query starts from the bound the neighbour's closest point and
  // its tile give: near x for a skin in order, it spares the traversal most tiles (and the tile,
  // visited here, is skipped there).
  pq.radius = INFINITY;
  if (near) {
    // The neighbour's closest point is a surface point: its distance bounds the closest one's.
    q.best_upper = std::sqrt(detail::distance_squared3(near, x));
    q.seen_tile = tile_at(near_at);
    visit_tile(q, q.seen_tile);
    pq.radius = radius_for(q.best_upper);
  }
  RTCPointQueryContext ctx;
  rtcInitPointQueryContext(&ctx);
  rtcPointQuery(scene_.get(), &pq, &ctx, &ClosestPointIndex::visit, &q);
  // Insertion sort of at most kMaxStarts candidates, nearest first.
  for (int i = 1; i < q.count; ++i)
    for (int j = i; j > 0 && q.cand[j].d < q.cand[j - 1].d; --j)
      std::swap(q.cand[j], q.cand[j - 1]);
  Starts out;
  for (int k = 0; k < q.count && out.count < kMaxStarts; ++k)
    if (k == 0 || q.cand[k].d - q.cand[k].sagitta <= q.best_upper) {
      out.lower_bound[out.count] = q.cand[k].d - q.cand[k].sagitta;
      out.at[out.count++] = location_of(q.cand[k]);
    }
  if (out.count == 0) {
    // Only where a sagitta underestimates how far the surface strays from its triangles (then
    // none of them came within the neighbour's distance): start from the neighbour's point.
    out.lower_bound[0] = 0;
    out.at[out.count++] = near ? near_at : SurfaceLocation{first_surface_, 0.5, 0.5};
  }
  return out;
}

SurfaceLocation ClosestPointIndex::location_of(const Candidate& c) const {
  const int per_ptex = rate_ * rate_ * 2;
  const int p = c.prim / per_ptex, local = c.prim % per_ptex;
  const int cell = local / 2, j = cell / rate_, i = cell % rate_;
  // Grid (i, j) of the triangle's corners; see the index layout above.
  const double u00 = double(i) / rate_, v00 = double(j) / rate_, h = 1.0 / rate_;
  double uv[3][2];
  if (local % 2 == 0) {
    uv[0][0] = u00;
    uv[0][1] = v00;
    uv[1][0] = u00 + h;
    uv[1][1] = v00;
    uv[2][0] = u00 + h;
    uv[2][1] = v00 + h;
  } else {
    uv[0][0] = u00;
    uv[0][1] = v00;
    uv[1][0] = u00 + h;
    uv[1][1] = v00 + h;
    uv[2][0] = u00;
    uv[2][1] = v00 + h;
  }
  SurfaceLocation at;
  at.ptex_face = p;
  at.u = c.w[0] * uv[0][0] + c.w[1] * uv[1][0] + c.w[2] * uv[2][0];
  at.v = c.w[0] * uv[0][1] + c.w[1] * uv[1][1] + c.w[2] * uv[2][1];
  // A start a rounding away from the ptex border is on it: Newton holds a parameter on its bound
  // only once there, and from just inside it a step clamped to the bound can fail to descend.
  const auto snap = [](double x) { return x < 1e-7 ? 0.0 : x > 1 - 1e-7 ? 1.0 : x; };
  at.u = snap(at.u);
  at.v = snap(at.v);
  return at;
}

/// Bounds of tile primID (Tile::lower, Tile::upper).
void ClosestPointIndex::tile_bounds(const RTCBoundsFunctionArguments* args) {
  const auto& self = *static_cast<const ClosestPointIndex*>(args->geometryUserPtr);
  RTCBounds& b = *args->bounds_o;
  const unsigned per_ptex = static_cast<unsigned>(self.tile_row_ * self.tile_row_);
  if (!self.surface_[args->primID / per_ptex]) {
    // Empty (lower > upper): Embree leaves the primitive out of the BVH.
    b.lower_x = b.lower_y = b.lower_z = INFINITY;
    b.upper_x = b.upper_y = b.upper_z = -INFINITY;
    return;
  }
  const Tile& T = self.tiles_[args->primID];
  b.lower_x = T.lower[0];
  b.lower_y = T.lower[1];
  b.lower_z = T.lower[2];
  b.upper_x = T.upper[0];
  b.upper_y = T.upper[1];
  b.upper_z = T.upper[2];
}

/// Query radius beyond which no cell can hold a candidate: best_upper and a float's rounding.
float ClosestPointIndex::radius_for(double best_upper) {
  return float(best_upper * (1 + 1e-6)) + 1e-30f;
}

/// Embree's callback for a tile: its triangles, then the query shrinks to what can matter.
bool ClosestPointIndex::visit(RTCPointQueryFunctionArguments* args) {
  Query& q = *static_cast<Query*>(args->userPtr);
  if (args->primID != q.seen_tile) visit_tile(q, args->primID);
  const float radius = radius_for(q.best_upper);
  if (radius < args->query->radius) {
    args->query->radius = radius;
    return true;
  }
  return false;
}

/// Adds the tile's triangles to the query's candidates and bound: measured together in float,
/// their distances made conservative by the lane's sagitta (which covers the float weights'
/// error) and the query's slack (the coordinates' rounding), so that a triangle is kept whenever
/// the double test would keep it.
void ClosestPointIndex::visit_tile(Query& q, unsigned tile) {
  const Tile& T = q.self->tiles_[tile];
  constexpr int kL = detail::TriangleLanes::kLanes;
  float d2[kL], wa[kL], wb[kL], wc[kL];
  detail::closest_points_on_triangles(T.lanes, q.xf, d2, wa, wb, wc);
  // The tile's triangles lie in one ptex face, of which a query keeps the nearest triangle: the
  // lanes only tighten the bound, and the nearest one that can matter becomes the candidate.
  int nearest = -1;
  double nearest_d = INFINITY, nearest_sagitta = 0;
  for (int l = 0; l < kL; ++l) {
    if (l > 0 && T.prim[l] == T.prim[0]) break;  // padding
    if (T.in_double[l] || !std::isfinite(d2[l])) {
      consider(q, T.prim[l]);
      continue;
    }
    // Told apart by the squared distance first, as in consider (1e-6: the distance's own
    // rounding, relative).
    const double sagitta = double(T.sagitta[l]) + q.slack;
    const double reach = (q.best_upper + sagitta) * (1 + 1e-6);
    if (double(d2[l]) > reach * reach) continue;
    const double d = std::sqrt(double(d2[l]));
    const double grown = (sagitta + 1e-6 * d) * (1 + 1e-6);  // rounded up
    if (d - grown > q.best_upper) continue;
    q.best_upper = std::min(q.best_upper, d + grown);
    if (d < nearest_d) nearest = l, nearest_d = d, nearest_sagitta = grown;
  }
  if (nearest < 0) return;
  Candidate cand;
  cand.prim = static_cast<int>(T.prim[nearest]);
  // On an edge or corner the weights off it are exactly 0, as closest_point_on_triangle's, and
  // those on it sum to 1 in double: a start on a ptex border lies on it (Newton, which holds a
  // parameter on its bound, stalls a float's rounding inside it).
  cand.w[0] = wa[nearest];
  cand.w[1] = wb[nearest];
  cand.w[2] = wc[nearest];
  if (wa[nearest] == 0)
    cand.w[1] = 1.0 - cand.w[2];
  else
    cand.w[0] = 1.0 - cand.w[1] - cand.w[2];
  cand.d = nearest_d;
  cand.sagitta = float(nearest_sagitta * (1 + 1e-6));
  keep(q, cand);
}

/// Adds triangle `prim` to the query's candidates and bound, measured in double.
void ClosestPointIndex::consider(Query& q, unsigned prim) {
  const ClosestPointIndex& self = *q.self;
  const unsigned* t = &self.tris_[3 * static_cast<size_t>(prim)];
  double a[3], b[3], c[3];
  for (int k = 0; k < 3; ++k) {
    a[k] = self.verts_[3 * t[0] + k];
    b[k] = self.verts_[3 * t[1] + k];
    c[k] = self.verts_[3 * t[2] + k];
  }
  Candidate cand;
  cand.prim = static_cast<int>(prim);
  detail::closest_point_on_triangle(q.x, a, b, c, cand.w);
  double cpt[3];
  for (int k = 0; k < 3; ++k) cpt[k] = cand.w[0] * a[k] + cand.w[1] * b[k] + cand.w[2] * c[k];
  const double d2 = detail::distance_squared3(cpt, q.x);
  cand.sagitta = self.sagitta_[prim / 2];
  // Most triangles a query reaches cannot matter (distance - sagitta > best_upper): told apart
  // by the squared distance, without the square root's latency.
  const double reach = q.best_upper + cand.sagitta;
  if (d2 > reach * reach) return;
  cand.d = std::sqrt(d2);
  keep(q, cand);
}

/// Adds a measured triangle to the query's candidates and bound when it can matter.
void ClosestPointIndex::keep(Query& q, const Candidate& cand) {
  const ClosestPointIndex& self = *q.self;
  if (cand.d - cand.sagitta > q.best_upper) return;
  q.best_upper = std::min(q.best_upper, cand.d + cand.sagitta);
  // Keep the nearest triangle per ptex face, and the kMaxStarts nearest faces.
  const int per_ptex = self.rate_ * self.rate_ * 2;
  const int face = cand.prim / per_ptex;
  int slot = -1;
  for (int k = 0; k < q.count; ++k)
    if (q.cand[k].prim / per_ptex == face) slot = k;
  if (slot >= 0) {
    if (cand.d < q.cand[slot].d) q.cand[slot] = cand;
  } else if (q.count < kMaxStarts) {
    q.cand[q.count++] = cand;
  } else {
    int worst = 0;
    for (int k = 1; k < q.count; ++k)
      if (q.cand[k].d > q.cand[worst].d) worst = k;
    if (cand.d < q.cand[worst].d) q.cand[worst] = cand;
  }
}

}  // namespace ptf
