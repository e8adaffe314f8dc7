// The projection onto the limit surface (limit_projection.h).
#include "limit_projection.h"

#include <algorithm>
#include <cstring>

#include "vec.h"

namespace ptf {
namespace {

using detail::dot3;

/// How near a ptex corner (in both parameters) an iterate tries the corner (newton_in_face).
constexpr double kCornerSnap = 1e-3;

/// The largest Newton step (|du| + |dv|) newton_in_face takes without evaluating where it lands:
/// Newton's error squares, so the point it reaches lies within about 1e-10 of a face of the
/// minimum, far below the float (u, v) stored (6e-8), and P and f there follow from the sample
/// it is computed from. On the UV sphere's 40k skin a third of the runs ended with such a step:
/// 12 % of the bind's surface evaluations.
constexpr double kUnevaluatedStep = 1e-5;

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
    const bool newton = ha > 0 && ha * hc - hb * hb > 1e-12 * (a * c + 1e-300);
    if (newton) {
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
    // A small full Newton step inside the face: taken unevaluated (kUnevaluatedStep), its point
    // and f from the quadratic model. Inside by a margin, so that no bound is reached and the
    // minimum stays interior (no exit edge).
    if (newton && !fix_u && !fix_v && std::abs(su) + std::abs(sv) < kUnevaluatedStep) {
      const double nu = at.u + su, nv = at.v + sv;
      if (nu > 1e-6 && nu < 1 - 1e-6 && nv > 1e-6 && nv < 1 - 1e-6) {
        f += gu * su + gv * sv + 0.5 * (a * su * su + 2 * b * su * sv + c * sv * sv);
        for (int k = 0; k < 3; ++k) s.P[k] += s.Du[k] * su + s.Dv[k] * sv;
        at.u = nu;
        at.v = nv;
        break;
      }
    }
    double t = 1.0;
    bool improved = false;
    SurfaceSample s2;
    SurfaceLocation next = at;
    // Halved while the step moves the point by more than the stored float precision: a point
    // nearer than that is the same stored location (and at an extraordinary vertex each halving
    // is evaluated one ring step deeper).
    for (int ls = 0; ls < 30 && t * (std::abs(su) + std::abs(sv)) >= 1e-7; ++ls, t *= 0.5) {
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
    // At an extraordinary vertex the parametrization is singular (the derivatives tend to 0 or
    // infinity toward it), so Newton only creeps linearly toward a minimum there, halving its
    // distance in 20 to 40 steps, each evaluated ever deeper in the vertex's ring: near a ptex
    // corner the corner itself is tried, and taken when it is no farther.
    const double corner_u = next.u < 0.5 ? 0.0 : 1.0, corner_v = next.v < 0.5 ? 0.0 : 1.0;
    if (std::abs(next.u - corner_u) < kCornerSnap && std::abs(next.v - corner_v) < kCornerSnap &&
        (next.u != corner_u || next.v != corner_v)) {
      const SurfaceLocation corner{next.ptex_face, corner_u, corner_v};
      SurfaceSample sc;
      const double fc = objective(corner, sc, true);
      if (fc <= f) next = corner, s2 = sc, f = fc;
    }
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
/// face matters: frames take their tangent from its parametrization.) For the same point reached
/// from two faces (within 1e-5 of its coordinates, the binding's accuracy), "equal" is what
/// Newton resolves: where f is flat across a border (a skin vertex on a symmetry plane of the
/// cage) it stops up to a few 1e-6 of a parameter short of it, and the two differ in f by up to
/// a few 1e-11 of it (catmark_nonman_edges: 3.5e-12; vertices over the edges of the pentagon
/// pyramid: 1.4e-11), hence 1e-9. Distinct points keep 1e-12.
bool preferred(const LocalMin& a, const LocalMin& b) {
  if (!(b.f < INFINITY)) return a.f < b.f;  // nothing found yet
  const double scale =
      std::max({std::abs(b.P[0]), std::abs(b.P[1]), std::abs(b.P[2])}) + std::sqrt(2 * b.f);
  const bool same_point = std::sqrt(detail::distance_squared3(a.P, b.P)) <= 1e-5 * scale;
  const double tie = (same_point ? 1e-9 : 1e-12) * b.f + 1e-300;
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

}  // namespace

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

}  // namespace ptf
