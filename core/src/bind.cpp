// bind: closest points of the limit surface for every skin vertex.
//
// 1. Tessellate every ptex face of the limit surface into a (G+1)^2 grid and put its cells in an
//    Embree scene, each bounded by its two triangles grown by how far the surface strays from them
//    (the cell's sagitta); rtcPointQuery gives each skin vertex its nearest triangles and so
//    starts (ptex face, u, v): one per face that could hold the closest point.
// 2. Newton iterations (exact Hessian from second derivatives, Gauss-Newton when it is not positive
//    definite, backtracking line search, the box [0,1]^2 as bounds) minimize |S(u,v) - x|^2.
// 3. When the minimum sits on a ptex border with the gradient pointing out, the search continues in
//    the neighbouring ptex face, seeded from samples along the shared edge.
#include <embree3/rtcore.h>
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <new>
#include <string>

#include "closest_point.h"
#include "limit_surface_impl.h"
#include "make_error.h"
#include "ptframes/bind_table.h"
#include "ptframes/error.h"
#include "vec.h"

namespace ptf {
namespace {

using detail::dot3;

void check_weights(Span<const float> w, size_t n, const char* what) {
  if (w.empty()) return;
  if (w.size != n)
    throw Error(ErrorCode::SizeMismatch, std::string(what) + " weights have " +
                                             std::to_string(w.size) + " values for " +
                                             std::to_string(n) + " skin vertices");
  for (size_t i = 0; i < n; ++i)
    if (!(w[i] >= 0.0f && w[i] <= 1.0f))  // also rejects NaN
      throw Error(ErrorCode::OutOfRange, std::string(what) + " weight of skin vertex " +
                                             std::to_string(i) + " is outside [0, 1]");
}

/// Up to this many ptex faces are refined per skin vertex (those whose tessellation could hide
/// the closest point, nearest first).
constexpr int kMaxStarts = 6;

struct Starts {
  SurfaceLocation at[kMaxStarts];
  double lower_bound[kMaxStarts];  ///< no surface point of that face region is closer than this
  int count = 0;
};

/// Embree scene over a tessellation of the limit surface. Each grid cell also stores how far the
/// surface strays from its two triangles (its sagitta), so a query knows which triangles could hide
/// a closer surface point than the nearest triangle suggests.
class LimitTessellation {
 public:
  LimitTessellation(const LimitSurface& surface, const double* cp, int rate) : rate_(rate) {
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
      SurfaceSample s;
      for (int j = 0; j < fine; ++j)
        for (int i = 0; i < fine; ++i) {
          surface.evaluate(cp, {p, double(i) / (2 * rate), double(j) / (2 * rate)}, s);
          for (int c = 0; c < 3; ++c) half[3 * (static_cast<size_t>(j) * fine + i) + c] = s.P[c];
        }
      float* grid = &verts_[3 * static_cast<size_t>(p) * row * row];
      for (int j = 0; j < row; ++j)
        for (int i = 0; i < row; ++i)
          for (int c = 0; c < 3; ++c)
            grid[3 * (j * row + i) + c] = float(
                half[3 * (static_cast<size_t>(2 * j) * fine + 2 * static_cast<size_t>(i)) + c]);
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
          // Deviation at the cell centre and edge midpoints from the bilinear cell, with margin.
          double dev = 0;
          const double mids[5][2] = {{0.5, 0.5}, {0.5, 0}, {0.5, 1}, {0, 0.5}, {1, 0.5}};
          for (const auto& m : mids) {
            const int row_j = 2 * j + int(2 * m[1]);
            const double* P = &half[3 * (static_cast<size_t>(row_j) * fine +
                                         static_cast<size_t>(2 * i + int(2 * m[0])))];
            for (int c = 0; c < 3; ++c) {
              const double bil = (1 - m[0]) * (1 - m[1]) * grid[3 * (j * row + i) + c] +
                                 m[0] * (1 - m[1]) * grid[3 * (j * row + i + 1) + c] +
                                 m[0] * m[1] * grid[3 * ((j + 1) * row + i + 1) + c] +
                                 (1 - m[0]) * m[1] * grid[3 * ((j + 1) * row + i) + c];
              dev = std::max(dev, std::abs(P[c] - bil));
            }
          }
          sagitta_[static_cast<size_t>(p) * rate * rate + static_cast<size_t>(j * rate + i)] =
              float(2.0 * std::sqrt(3.0) * dev);
        }
    });
    device_ = rtcNewDevice("verbose=0");
    if (!device_) throw Error(ErrorCode::ResourceLimit, "Embree device could not be created");
    scene_ = rtcNewScene(device_);
    // One user primitive per cell, bounded by its triangles grown by its own sagitta: a query
    // then reaches exactly the cells that could hold a closer surface point, instead of every
    // triangle within the largest sagitta of the whole cage (on a creased, irregular cage the
    // largest is 8x the median and as long as a cell).
    RTCGeometry geom = rtcNewGeometry(device_, RTC_GEOMETRY_TYPE_USER);
    rtcSetGeometryUserPrimitiveCount(geom, static_cast<unsigned>(sagitta_.size()));
    rtcSetGeometryUserData(geom, this);
    rtcSetGeometryBoundsFunction(geom, &LimitTessellation::cell_bounds, this);
    rtcSetGeometryIntersectFunction(geom, [](const RTCIntersectFunctionNArguments*) {});
    rtcSetGeometryOccludedFunction(geom, [](const RTCOccludedFunctionNArguments*) {});
    rtcCommitGeometry(geom);
    rtcAttachGeometry(scene_, geom);
    rtcReleaseGeometry(geom);
    rtcCommitScene(scene_);
    if (rtcGetDeviceError(device_) != RTC_ERROR_NONE)
      throw Error(ErrorCode::ResourceLimit, "Embree could not build the closest-point index");
  }
  ~LimitTessellation() {
    if (scene_) rtcReleaseScene(scene_);
    if (device_) rtcReleaseDevice(device_);
  }
  LimitTessellation(const LimitTessellation&) = delete;
  LimitTessellation& operator=(const LimitTessellation&) = delete;

  /// The grid cell holding a location.
  unsigned cell_at(const SurfaceLocation& at) const {
    const int i = std::clamp(static_cast<int>(at.u * rate_), 0, rate_ - 1);
    const int j = std::clamp(static_cast<int>(at.v * rate_), 0, rate_ - 1);
    return static_cast<unsigned>(at.ptex_face * rate_ * rate_ + j * rate_ + i);
  }

  /// Start locations for a query point: in every ptex face whose triangles could hold the closest
  /// surface point (triangle distance - sagitta below the best triangle distance + sagitta), the
  /// nearest triangle point, nearest faces first.
  ///   near  a limit point (a neighbour's closest point), at `near_at`: the query starts with the
  ///         radius it implies instead of an unbounded one, which spares the BVH traversal most
  ///         cells (null: unbounded)
  Starts starts(const double x[3], const double* near = nullptr,
                const SurfaceLocation& near_at = {}) const {
    Query q;
    q.self = this;
    q.x = x;
    RTCPointQuery pq;
    pq.x = float(x[0]);
    pq.y = float(x[1]);
    pq.z = float(x[2]);
    pq.time = 0.0f;
    // A candidate that can matter (distance - its sagitta <= best_upper) has its grown cell bounds
    // within best_upper of x, so the query starts from the best_upper of the cell that holds the
    // neighbour's closest point: near x for a skin in order, it spares the traversal most cells.
    pq.radius = INFINITY;
    if (near) {
      const unsigned cell = cell_at(near_at);
      consider(q, 2 * cell);
      consider(q, 2 * cell + 1);
      pq.radius = radius_for(q.best_upper);
    }
    RTCPointQueryContext ctx;
    rtcInitPointQueryContext(&ctx);
    rtcPointQuery(scene_, &pq, &ctx, &LimitTessellation::visit, &q);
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
    if (out.count == 0) {  // unreachable for finite input
      out.lower_bound[0] = 0;
      out.at[out.count++] = {first_surface_, 0.5, 0.5};
    }
    return out;
  }

 private:
  struct Candidate {
    int prim;
    double w[3];
    double d;
    float sagitta;
  };
  struct Query {
    const LimitTessellation* self = nullptr;
    const double* x = nullptr;
    Candidate cand[kMaxStarts];  // best triangle per ptex face
    int count = 0;
    double best_upper = INFINITY;  // min over triangles of distance + sagitta
  };

  SurfaceLocation location_of(const Candidate& c) const {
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
    return at;
  }

  /// Bounds of cell primID: its four grid corners grown by its sagitta (and a float's rounding).
  static void cell_bounds(const RTCBoundsFunctionArguments* args) {
    const auto& self = *static_cast<const LimitTessellation*>(args->geometryUserPtr);
    RTCBounds& out = *args->bounds_o;
    if (!self.surface_[args->primID / static_cast<unsigned>(self.rate_ * self.rate_)]) {
      // Empty (lower > upper): Embree leaves the primitive out of the BVH.
      out.lower_x = out.lower_y = out.lower_z = INFINITY;
      out.upper_x = out.upper_y = out.upper_z = -INFINITY;
      return;
    }
    const unsigned* t = &self.tris_[6 * static_cast<size_t>(args->primID)];
    float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int k : {0, 1, 2, 5})  // the cell's two triangles share 0 and 2: corners 0, 1, 2, 5
      for (int c = 0; c < 3; ++c) {
        const float x = self.verts_[3 * static_cast<size_t>(t[k]) + c];
        lo[c] = std::min(lo[c], x);
        hi[c] = std::max(hi[c], x);
      }
    const float grow = self.sagitta_[args->primID];
    for (int c = 0; c < 3; ++c) {
      const float pad = grow + 1e-6f * (std::abs(lo[c]) + std::abs(hi[c])) + 1e-30f;
      lo[c] -= pad;
      hi[c] += pad;
    }
    RTCBounds& b = *args->bounds_o;
    b.lower_x = lo[0];
    b.lower_y = lo[1];
    b.lower_z = lo[2];
    b.upper_x = hi[0];
    b.upper_y = hi[1];
    b.upper_z = hi[2];
  }

  /// Query radius beyond which no cell can hold a candidate: best_upper and a float's rounding.
  static float radius_for(double best_upper) { return float(best_upper * (1 + 1e-6)) + 1e-30f; }

  /// Embree's callback for a cell: both its triangles, then the query shrinks to what can matter.
  static bool visit(RTCPointQueryFunctionArguments* args) {
    Query& q = *static_cast<Query*>(args->userPtr);
    consider(q, 2 * args->primID);
    consider(q, 2 * args->primID + 1);
    const float radius = radius_for(q.best_upper);
    if (radius < args->query->radius) {
      args->query->radius = radius;
      return true;
    }
    return false;
  }

  /// Adds triangle `prim` to the query's candidates and bound.
  static void consider(Query& q, unsigned prim) {
    const LimitTessellation& self = *q.self;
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
    cand.d = std::sqrt(detail::distance_squared3(cpt, q.x));
    cand.sagitta = self.sagitta_[prim / 2];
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

  int rate_;
  std::vector<float> verts_;
  std::vector<unsigned> tris_;
  std::vector<float> sagitta_;  ///< per grid cell
  std::vector<char> surface_;   ///< per ptex face: has a limit surface (not a hole)
  int first_surface_ = 0;       ///< first ptex face with a surface
  RTCDevice device_ = nullptr;
  RTCScene scene_ = nullptr;
};

struct LocalMin {
  SurfaceLocation at;
  double f = INFINITY;      ///< half squared distance
  int exit_edge = -1;       ///< ptex edge the minimum would continue across, -1 when interior
  double P[3] = {0, 0, 0};  ///< the limit point at `at`
};

/// Box-constrained Newton on one ptex face.
LocalMin newton_in_face(const LimitSurface& surface, const double* cp, const double x[3],
                        SurfaceLocation at, int max_iterations) {
  auto objective = [&](const SurfaceLocation& l, SurfaceSample& s, bool second) {
    surface.evaluate(cp, l, s, second);
    double d[3];
    detail::sub3(s.P, x, d);
    return 0.5 * dot3(d, d);
  };
  if (!std::isfinite(at.u) || !std::isfinite(at.v)) at = {at.ptex_face, 0.5, 0.5};
  at.u = std::clamp(at.u, 0.0, 1.0);
  at.v = std::clamp(at.v, 0.0, 1.0);
  SurfaceSample s;
  double f = objective(at, s, true);
  double gu = 0, gv = 0;
  for (int it = 0; it < max_iterations; ++it) {
    double d[3];
    detail::sub3(s.P, x, d);
    gu = dot3(s.Du, d);
    gv = dot3(s.Dv, d);
    double a = dot3(s.Du, s.Du), b = dot3(s.Du, s.Dv), c = dot3(s.Dv, s.Dv);
    const double ha = a + dot3(s.Duu, d), hb = b + dot3(s.Duv, d), hc = c + dot3(s.Dvv, d);
    if (ha > 0 && ha * hc - hb * hb > 1e-12 * (a * c + 1e-300)) {
      a = ha;
      b = hb;
      c = hc;
    } else {  // Gauss-Newton with a little damping keeps the step a descent direction
      const double damp = 1e-9 * (a + c) + 1e-300;
      a += damp;
      c += damp;
    }
    // Active set: a parameter on a bound whose descent direction leaves the box stays fixed and
    // the step is the Newton step of the remaining parameter.
    const bool fix_u = (at.u <= 0 && gu > 0) || (at.u >= 1 && gu < 0);
    const bool fix_v = (at.v <= 0 && gv > 0) || (at.v >= 1 && gv < 0);
    double su = 0, sv = 0;
    if (fix_u && fix_v) break;
    if (fix_u) {
      sv = c > 0 ? -gv / c : 0;
    } else if (fix_v) {
      su = a > 0 ? -gu / a : 0;
    } else {
      const double det = a * c - b * b;
      if (!(det > 0)) break;
      su = -(c * gu - b * gv) / det;
      sv = -(a * gv - b * gu) / det;
    }
    // A step below the stored float precision is not taken: quadratic convergence makes the
    // point it would reach indistinguishable, and it would cost an evaluation.
    if (std::abs(su) + std::abs(sv) < 1e-7) break;
    double t = 1.0;
    bool improved = false;
    SurfaceSample s2;
    SurfaceLocation next = at;
    for (int ls = 0; ls < 30; ++ls, t *= 0.5) {
      next.u = std::clamp(at.u + t * su, 0.0, 1.0);
      next.v = std::clamp(at.v + t * sv, 0.0, 1.0);
      const double f2 = objective(next, s2, true);
      if (f2 < f) {
        improved = true;
        f = f2;
        break;
      }
    }
    if (!improved) break;
    const double moved = std::abs(next.u - at.u) + std::abs(next.v - at.v);
    at = next;
    s = s2;
    // 1e-7 of a face is the float (u,v) that is stored; Newton converges quadratically here, so
    // the step after this one would be far below it.
    if (moved < 1e-7) break;
  }
  double d[3];
  detail::sub3(s.P, x, d);
  gu = dot3(s.Du, d);
  gv = dot3(s.Dv, d);
  LocalMin m;
  m.at = at;
  m.f = f;
  std::memcpy(m.P, s.P, sizeof m.P);
  // f decreases by leaving the box through the bound the iterate sits on: continue next door.
  const double eps = 1e-9;
  double best = 0;
  auto consider = [&](bool on_bound, double outward, int edge) {
    if (on_bound && outward > best) {
      best = outward;
      m.exit_edge = edge;
    }
  };
  consider(at.v <= eps, gv, 0);
  consider(at.u >= 1 - eps, -gu, 1);
  consider(at.v >= 1 - eps, -gv, 2);
  consider(at.u <= eps, gu, 3);
  return m;
}

/// Whether minimum a is preferred over b: nearer, and between distances equal to rounding (a
/// point on a ptex border is a minimum of both faces) the lower ptex face, so that the face a
/// border vertex is bound to does not depend on the order the search visited them in. (The
/// face matters: frames take their tangent from its parametrization.)
bool preferred(const LocalMin& a, const LocalMin& b) {
  if (!(b.f < INFINITY)) return a.f < b.f;  // nothing found yet
  const double tie = 1e-12 * b.f + 1e-300;
  if (a.f < b.f - tie) return true;
  return a.f <= b.f + tie && a.at.ptex_face < b.at.ptex_face;
}

/// Ptex faces a vertex's search has already minimized in, from any start.
struct SearchedFaces {
  static constexpr int kMax = 64;
  int face[kMax];
  int count = 0;
  bool contains(int p) const { return std::find(face, face + count, p) != face + count; }
  void add(int p) {
    if (count < kMax) face[count++] = p;
  }
};

/// Closest point from a start location, following the minimum across ptex borders. A walk stops
/// at a face an earlier walk of this vertex minimized in: it would descend to the minimum found
/// there again.
LocalMin closest_point_from(const LimitSurface& surface, const double* cp, const double x[3],
                            SurfaceLocation start, int max_iterations, SearchedFaces& searched) {
  LocalMin best = newton_in_face(surface, cp, x, start, max_iterations);
  int visited[16];
  int nvisited = 0;
  visited[nvisited++] = best.at.ptex_face;
  searched.add(best.at.ptex_face);
  LocalMin cur = best;
  while (cur.exit_edge >= 0 && nvisited < 16) {
    const int next = surface.ptex_neighbor(cur.at.ptex_face, cur.exit_edge);
    if (next < 0 || std::find(visited, visited + nvisited, next) != visited + nvisited) break;
    if (searched.contains(next)) break;
    visited[nvisited++] = next;
    searched.add(next);
    // Seed in the neighbour: where the exit point lies on the shared edge. Edges are walked
    // counter-clockwise (edge 0: v = 0, 1: u = 1, 2: v = 1, 3: u = 0), so a shared edge runs the
    // other way in the neighbour; both ends of the correspondence are tried, which keeps the
    // seed right even where a sub-quad's ptex orientation disagrees. Without a shared edge found
    // (a face adjacent to itself on tiny cages), samples along every border decide.
    const auto on_edge = [next](int e, double a) {
      const double uv[4][2] = {{a, 0}, {1, a}, {1 - a, 1}, {0, 1 - a}};
      return SurfaceLocation{next, uv[e][0], uv[e][1]};
    };
    const double along[4] = {cur.at.u, cur.at.v, 1 - cur.at.u, 1 - cur.at.v};
    const double a = along[cur.exit_edge];
    SurfaceLocation seed{next, 0.5, 0.5};
    double seed_f = INFINITY;
    SurfaceSample s;
    const auto try_seed = [&](const SurfaceLocation& l) {
      surface.evaluate(cp, l, s);
      const double f = 0.5 * detail::distance_squared3(s.P, x);
      if (f < seed_f) {
        seed_f = f;
        seed = l;
      }
    };
    bool shared = false;
    for (int e = 0; e < 4; ++e)
      if (surface.ptex_neighbor(next, e) == cur.at.ptex_face) {
        shared = true;
        try_seed(on_edge(e, 1 - a));
        try_seed(on_edge(e, a));
      }
    if (!shared)
      for (int e = 0; e < 4; ++e)
        for (int k = 0; k <= 8; ++k) try_seed(on_edge(e, k / 8.0));
    cur = newton_in_face(surface, cp, x, seed, max_iterations);
    if (preferred(cur, best))
      best = cur;
    else if (cur.f > best.f * (1 + 1e-12) + 1e-300)
      break;  // no better over there: stop
  }
  return best;
}

/// The best local minimum over all starts.
LocalMin closest_point(const LimitSurface& surface, const double* cp, const double x[3],
                       const Starts& starts, int max_iterations) {
  LocalMin best;
  SearchedFaces searched;
  for (int k = 0; k < starts.count; ++k) {
    // Starts come nearest first; one whose region cannot beat the best distance found is skipped,
    // and so is one in a face already searched.
    if (k > 0 && starts.lower_bound[k] >= std::sqrt(2.0 * best.f)) continue;
    if (searched.contains(starts.at[k].ptex_face)) continue;
    const LocalMin m = closest_point_from(surface, cp, x, starts.at[k], max_iterations, searched);
    if (preferred(m, best)) best = m;
  }
  return best;
}

}  // namespace

void BindOptions::validate() const {
  if (tessellation_rate < 0 || tessellation_rate > 64)
    throw make_error(ErrorCode::OutOfRange, "tessellation rate ", tessellation_rate,
                     " is outside [0, 64] (0: automatic)");
  if (max_newton_iterations < 1 || max_newton_iterations > 1000)
    throw Error(ErrorCode::OutOfRange, "Newton iterations must be in [1, 1000]");
  if (std::isnan(max_distance) || max_distance <= 0)
    throw Error(ErrorCode::OutOfRange, "max distance must be > 0 (infinity binds every vertex)");
  const FrameWeights dw = default_weights;
  if (!(dw.translation >= 0 && dw.translation <= 1 && dw.rotation >= 0 && dw.rotation <= 1))
    throw Error(ErrorCode::OutOfRange, "default frame weights must be in [0, 1]");
}

BindTable bind(const LimitSurface& surface, Span<const float> skin, const BindInputs& in,
               const BindOptions& opt) {
  try {
    // The topology is the surface's, validated when it was created.
    const CageTopology& topology = surface.topology();
    validate_positions(topology, in.cage_positions.data, in.cage_positions.size);
    if (skin.size == 0) throw Error(ErrorCode::EmptyMesh, "skin has no vertices");
    if (skin.size % 3 != 0)
      throw Error(ErrorCode::SizeMismatch, "skin positions are not a multiple of 3 values");
    const size_t n = skin.size / 3;
    validate_points(skin.data, skin.size, "skin");
    opt.validate();
    const FrameWeights dw = opt.default_weights;
    check_weights(in.translation_weights, n, "translation");
    check_weights(in.rotation_weights, n, "rotation");

    const double per_ptex = double(n) / surface.ptex_face_count();
    // Measured on 1024- and 10000-quad and 968- and 10082-triangle cages with 10k..1M skins: these
    // thresholds pick the fastest rate or one within 5 % of it (the previous 4 / 16 ones cost up
    // to 45 % on sparse skins: the index is built per ptex face, searched per vertex).
    const int rate = opt.tessellation_rate > 0 ? opt.tessellation_rate
                     : per_ptex < 2            ? 1
                     : per_ptex < 20           ? 2
                     : per_ptex < 200          ? 3
                                               : 4;
    if (opt.memory_limit_bytes > 0) {
      // The search index (grid points, triangles, cell bounds) and the per-vertex results.
      const double nptex = surface.ptex_face_count();
      const double index = nptex * ((rate + 1) * (rate + 1) * 12 + rate * rate * (2 * 12 + 4));
      const double total = index + double(surface.control_point_count()) * 24 + double(n) * 64;
      if (total > double(opt.memory_limit_bytes))
        throw Error(ErrorCode::ResourceLimit,
                    "binding needs about " + std::to_string(int64_t(total / 1e6)) +
                        " MB (search index " + std::to_string(int64_t(index / 1e6)) + " MB for " +
                        std::to_string(int64_t(nptex)) + " ptex faces at tessellation rate " +
                        std::to_string(rate) + "), over the limit of " +
                        std::to_string(opt.memory_limit_bytes / 1000000) + " MB");
    }
    std::vector<double> cp(3 * static_cast<size_t>(surface.control_point_count()));
    surface.compute_control_points(in.cage_positions.data, cp.data());
    const LimitTessellation tess(surface, cp.data(), rate);

    std::vector<BoundLocation> locations(n);
    // A vertex whose search found no finite closest point is an error, never a silently unbound
    // vertex; the lowest such index is reported, whatever the thread count.
    std::atomic<size_t> lost{n};
    const auto note_lost = [&lost](size_t i) {
      size_t seen = lost.load();
      while (i < seen && !lost.compare_exchange_weak(seen, i)) {
      }
    };
    const double max_f =
        std::isinf(opt.max_distance) ? INFINITY : 0.5 * opt.max_distance * opt.max_distance;
    // Batches between progress reports; the callback always runs on the calling thread.
    const size_t batch = std::max<size_t>(4096, n / 200);
    auto last_report = std::chrono::steady_clock::now();
    for (size_t begin = 0; begin < n; begin += batch) {
      const size_t end = std::min(n, begin + batch);
      // Fixed blocks of kBlock vertices, each in skin order: a vertex's search is bounded by its
      // predecessor's closest point (skins are mostly ordered spatially), and the blocks do not
      // depend on how TBB splits the work, so neither does the result.
      constexpr size_t kBlock = 64;
      tbb::parallel_for(tbb::blocked_range<size_t>(0, (end - begin + kBlock - 1) / kBlock),
                        [&](const tbb::blocked_range<size_t>& blocks) {
                          for (size_t blk = blocks.begin(); blk < blocks.end(); ++blk) {
                            const size_t b0 = begin + blk * kBlock, b1 = std::min(end, b0 + kBlock);
                            double near[3];
                            SurfaceLocation near_at;
                            bool have_near = false;  // the previous vertex found a closest point
                            for (size_t i = b0; i < b1; ++i) {
                              const double x[3] = {skin[3 * i], skin[3 * i + 1], skin[3 * i + 2]};
                              const LocalMin m =
                                  closest_point(surface, cp.data(), x,
                                                tess.starts(x, have_near ? near : nullptr, near_at),
                                                opt.max_newton_iterations);
                              have_near = m.at.ptex_face >= 0 && std::isfinite(m.f);
                              std::memcpy(near, m.P, sizeof near);
                              near_at = m.at;
                              if (m.f <= max_f)
                                locations[i] = {m.at.ptex_face, float(m.at.u), float(m.at.v)};
                              else if (!have_near)
                                note_lost(i);
                            }
                          }
                        });
      if (lost.load() < n)
        throw Error(ErrorCode::DegenerateGeometry,
                    "skin vertex " + std::to_string(lost.load()) +
                        " found no closest point on the affector's limit surface (its patches "
                        "evaluate to non-finite values there)");
      if (in.progress) {
        const auto now = std::chrono::steady_clock::now();
        if (end == n || now - last_report > std::chrono::milliseconds(200)) {
          last_report = now;
          if (!in.progress(double(end) / double(n)))
            throw Error(ErrorCode::Cancelled, "bind cancelled");
        }
      }
    }

    std::vector<float> t(n, dw.translation), r(n, dw.rotation);
    if (!in.translation_weights.empty())
      t.assign(in.translation_weights.data, in.translation_weights.data + n);
    if (!in.rotation_weights.empty())
      r.assign(in.rotation_weights.data, in.rotation_weights.data + n);
    return BindTable(
        surface,
        std::vector<float>(in.cage_positions.data, in.cage_positions.data + in.cage_positions.size),
        std::vector<float>(skin.data, skin.data + skin.size), std::move(locations), std::move(t),
        std::move(r),
        std::vector<int>(in.skin_face_sizes.data,
                         in.skin_face_sizes.data + in.skin_face_sizes.size),
        std::vector<int>(in.skin_face_vertices.data,
                         in.skin_face_vertices.data + in.skin_face_vertices.size));
  } catch (const std::bad_alloc&) {
    throw Error(ErrorCode::ResourceLimit,
                "out of memory while binding " + std::to_string(skin.size / 3) + " skin vertices");
  }
}

}  // namespace ptf
