// Exact limit evaluation near a smooth interior extraordinary vertex (exact_patch.h).
#include "exact_patch.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>

#include "make_error.h"
#include "scalar_rules.h"

namespace ptf {

namespace {
/// Steps after which a point is taken to be c itself (nearer than 2^-64: the surface then lies
/// within 0.66^64 = 3e-12 of c's limit point, the slowest contraction being a valence-64 ring's).
constexpr int kMaxSteps = 64;
}  // namespace

int ring_lattice_point(int N, int i, int j) {
  // Row j of the lattice, column i (see exact_patch.h: c's child at (1,1), e_0's side along i).
  const int rows[5][5] = {
      {-1, N, 2 * N, 2 * N + 1, 2 * N + 8},
      {1 + 2 % N, 0, 1, 2 * N + 2, 2 * N + 9},
      {N + 2, 2, N + 1, 2 * N + 3, 2 * N + 10},
      {2 * N + 7, 2 * N + 6, 2 * N + 5, 2 * N + 4, 2 * N + 11},
      {2 * N + 16, 2 * N + 15, 2 * N + 14, 2 * N + 13, 2 * N + 12},
  };
  return rows[j][i];
}

namespace {
void fill_weights_at_c(RingSubdivision& S);
int derivative_steps(int N);
/// derivative_steps on a boundary: its curve contracts by 1/2 per step, the faces by no less
/// than the interior's valence-3 rate (0.41); 18 steps keep 0.41^18 = 1e-7 of conditioning.
constexpr int kBoundaryConditionedSteps = 18;
}  // namespace

RingSubdivision RingSubdivision::make(int N, int missing) {
  if (N < 2 || N > kMaxExactValence)
    throw make_error(ErrorCode::OutOfRange, "valence ", N, " has no exact ring subdivision");
  if (missing == 0 || missing >= N || missing < -1)
    throw make_error(ErrorCode::OutOfRange, "face ", missing, " of a valence-", N,
                     " ring cannot be the absent one");
  const int D = 2 * N + 8;
  using Row = std::vector<double>;
  const Row zero(static_cast<size_t>(D), 0.0);
  auto unit = [&](int i) {
    Row r = zero;
    r[static_cast<size_t>(i)] = 1.0;
    return r;
  };
  auto add = [](Row& to, const Row& r, double w) {
    for (size_t i = 0; i < to.size(); ++i) to[i] += w * r[i];
  };
  auto face_point = [&](int a, int b, int c, int d) {
    Row r = zero;
    for (int i : {a, b, c, d}) r[static_cast<size_t>(i)] += 0.25;
    return r;
  };
  // Catmull-Clark's smooth rules: an edge point is the mean of its ends and its faces' points, a
  // vertex of valence n moves to (n-2)/n of itself plus 1/n^2 of its neighbours and face points.
  auto edge_point = [&](int a, int b, const Row& F1, const Row& F2) {
    Row r = unit(a);
    add(r, unit(b), 1.0);
    add(r, F1, 1.0);
    add(r, F2, 1.0);
    for (double& x : r) x *= 0.25;
    return r;
  };
  auto vertex_point = [&](int v, const std::vector<int>& neighbours,
                          const std::vector<const Row*>& faces) {
    const double n = static_cast<double>(neighbours.size());
    Row r = unit(v);
    for (double& x : r) x *= (n - 2) / n;
    for (int u : neighbours) r[static_cast<size_t>(u)] += 1.0 / (n * n);
    for (const Row* F : faces) add(r, *F, 1.0 / (n * n));
    return r;
  };
  // The crease rules along a boundary.
  auto midpoint = [&](int a, int b) {
    Row r = zero;
    r[static_cast<size_t>(a)] += 0.5;
    r[static_cast<size_t>(b)] += 0.5;
    return r;
  };
  auto crease_vertex = [&](int v, int a, int b) {
    Row r = zero;
    r[static_cast<size_t>(v)] += 0.75;
    r[static_cast<size_t>(a)] += 0.125;
    r[static_cast<size_t>(b)] += 0.125;
    return r;
  };
  auto e = [&](int i) { return 1 + (i % N + N) % N; };
  auto f = [&](int i) { return N + 1 + (i % N + N) % N; };
  auto o = [&](int i) { return 2 * N + 1 + i; };
  auto has_face = [&](int i) { return (i % N + N) % N != missing; };
  const bool side0 = missing == N - 1, side1 = missing == 1;
  std::vector<Row> F(static_cast<size_t>(N), zero);
  for (int i = 0; i < N; ++i)
    if (has_face(i)) F[static_cast<size_t>(i)] = face_point(0, e(i), f(i), e(i + 1));
  const Row FA = side0 ? zero : face_point(f(N - 1), o(0), o(1), e(0));
  const Row FB = face_point(e(0), o(1), o(2), f(0));
  const Row FC = face_point(f(0), o(2), o(3), o(4));
  const Row FD = face_point(e(1), f(0), o(4), o(5));
  const Row FE = side1 ? zero : face_point(f(1), e(1), o(5), o(6));
  const Row& F0 = F[0];
  const Row& F1 = F[1 % static_cast<size_t>(N)];
  const Row& Flast = F[static_cast<size_t>(N - 1)];

  std::vector<Row> rows(static_cast<size_t>(2 * N + 17), zero);
  if (missing < 0) {
    std::vector<int> nb;
    std::vector<const Row*> faces;
    for (int i = 0; i < N; ++i) nb.push_back(e(i)), faces.push_back(&F[static_cast<size_t>(i)]);
    rows[0] = vertex_point(0, nb, faces);
  } else {
    rows[0] = crease_vertex(0, e(missing), e(missing + 1));
  }
  for (int i = 0; i < N; ++i) {
    const bool on_boundary = missing >= 0 && (i == missing || i == (missing + 1) % N);
    rows[static_cast<size_t>(e(i))] =
        on_boundary ? midpoint(0, e(i))
                    : edge_point(0, e(i), F[static_cast<size_t>((i + N - 1) % N)],
                                 F[static_cast<size_t>(i)]);
    rows[static_cast<size_t>(f(i))] = F[static_cast<size_t>(i)];
  }
  if (!side0) rows[static_cast<size_t>(o(0))] = edge_point(f(N - 1), e(0), Flast, FA);
  rows[static_cast<size_t>(o(1))] =
      side0 ? crease_vertex(e(0), 0, o(1))
            : vertex_point(e(0), {0, f(N - 1), o(1), f(0)}, {&Flast, &F0, &FB, &FA});
  rows[static_cast<size_t>(o(2))] = edge_point(e(0), f(0), F0, FB);
  rows[static_cast<size_t>(o(3))] =
      vertex_point(f(0), {e(0), o(2), o(4), e(1)}, {&F0, &FB, &FC, &FD});
  rows[static_cast<size_t>(o(4))] = edge_point(f(0), e(1), F0, FD);
  rows[static_cast<size_t>(o(5))] =
      side1 ? crease_vertex(e(1), 0, o(5))
            : vertex_point(e(1), {f(0), o(5), f(1), 0}, {&F0, &FD, &FE, &F1});
  if (!side1) rows[static_cast<size_t>(o(6))] = edge_point(e(1), f(1), F1, FE);
  // The lattice's last column and row, (4, 0) .. (4, 4) .. (0, 4).
  const size_t extra = static_cast<size_t>(D);
  rows[extra + 0] = FA;
  rows[extra + 1] = side0 ? midpoint(e(0), o(1)) : edge_point(e(0), o(1), FA, FB);
  rows[extra + 2] = FB;
  rows[extra + 3] = edge_point(f(0), o(2), FB, FC);
  rows[extra + 4] = FC;
  rows[extra + 5] = edge_point(f(0), o(4), FC, FD);
  rows[extra + 6] = FD;
  rows[extra + 7] = side1 ? midpoint(e(1), o(5)) : edge_point(e(1), o(5), FD, FE);
  rows[extra + 8] = FE;

  RingSubdivision S;
  S.valence = N;
  S.missing = missing;
  S.boundary_e0 = side0;
  S.boundary_e1 = side1;
  S.conditioned_steps = missing < 0 ? derivative_steps(N) : kBoundaryConditionedSteps;
  S.begin.push_back(0);
  for (const Row& r : rows) {
    for (int i = 0; i < D; ++i)
      if (r[static_cast<size_t>(i)] != 0.0) {
        S.source.push_back(i);
        S.weight.push_back(r[static_cast<size_t>(i)]);
      }
    S.begin.push_back(static_cast<int>(S.source.size()));
  }
  fill_weights_at_c(S);
  return S;
}

namespace {

/// Where a point (s, t) of the quad lies: after k steps, in the quarter whose 4x4 lattice starts
/// at (i0, j0) of the next step, at that quarter's (a, b); at_c when it is c itself (nearer than
/// 2^-kMaxSteps), then k = kMaxSteps.
struct Descent {
  int k = 0;
  int i0 = 1, j0 = 1;
  double a = 0, b = 0;
  bool at_c = false;
};

Descent descend(double s, double t) {
  Descent d;
  s = std::clamp(s, 0.0, 1.0);
  t = std::clamp(t, 0.0, 1.0);
  while (std::max(s, t) < 0.5 && d.k < kMaxSteps) s *= 2, t *= 2, ++d.k;
  if (s >= 0.5 && t < 0.5) {
    d.i0 = 1, d.j0 = 0, d.a = 2 * s - 1, d.b = 2 * t;
  } else if (s >= 0.5) {
    d.i0 = 1, d.j0 = 1, d.a = 2 * s - 1, d.b = 2 * t - 1;
  } else if (t >= 0.5) {
    d.i0 = 0, d.j0 = 1, d.a = 2 * s, d.b = 2 * t - 1;
  } else {
    d.at_c = true;
  }
  return d;
}

/// Steps after which derivatives stay well conditioned. A step contracts the ring toward c by
/// the subdominant eigenvalue lambda of Catmull-Clark's subdivision matrix, and the derivatives
/// are differences of the contracted points: after k steps, rounding of 1e-16 of the ring's size
/// becomes 1e-16 / lambda^k of theirs. k is kept to lambda^k >= 1e-6 (valence 3: 15 steps, 4:
/// 19, 64: 32); nearer c, the derivatives are those at that depth (their plane converges to the
/// tangent plane; their size has no limit at c).
int derivative_steps(int N) {
  const double a = 2 * M_PI / N;
  const double lambda = (5 + std::cos(a) + std::cos(a / 2) * std::sqrt(2 * (9 + std::cos(a)))) / 16;
  return static_cast<int>(std::floor(std::log(1e-6) / std::log(lambda)));
}

/// The 16 B-spline weights of the descent's quarter, per value: P, Ds, Dt, then Dss, Dst, Dtt. A
/// quarter along a boundary side of the quad folds its phantom row in (weight 0 on that row).
void quarter_weights(const RingSubdivision& S, const Descent& d, double w[6][16]) {
  double Bs[4], Ds[4], DDs[4], Bt[4], Dt[4], DDt[4];
  const bool t_boundary = S.boundary_e0 && d.j0 == 0;  // the e_0 quarter, row 0 beyond c-e_0
  const bool s_boundary = S.boundary_e1 && d.i0 == 0;  // the e_1 quarter, column 0 beyond c-e_1
  rules::bspline_basis(d.a, s_boundary, false, Bs, Ds, DDs);
  rules::bspline_basis(d.b, t_boundary, false, Bt, Dt, DDt);
  for (int jj = 0; jj < 4; ++jj)
    for (int ii = 0; ii < 4; ++ii) {
      const int q = 4 * jj + ii;
      w[0][q] = Bs[ii] * Bt[jj], w[1][q] = Ds[ii] * Bt[jj], w[2][q] = Bs[ii] * Dt[jj];
      w[3][q] = DDs[ii] * Bt[jj], w[4][q] = Ds[ii] * Dt[jj], w[5][q] = Bs[ii] * DDt[jj];
    }
}

/// Weights over the ring of values [first, last) of quarter_weights at a descent (derivatives
/// scaled to the quad's parameters), into out[value][point].
void carry_back(const RingSubdivision& S, const Descent& d, int first, int last,
                double out[6][kMaxExactPoints]) {
  const int N = S.valence, D = 2 * N + 8;
  double w[6][16];
  quarter_weights(S, d, w);
  // Per point of the current level, 6 values: the quarter's weights, then carried back through
  // the steps (each step's transpose applied to them).
  std::array<double, size_t{6} * (kMaxExactPoints + 9)> buffer_a, buffer_b;
  double* cur = buffer_a.data();
  double* prev = buffer_b.data();
  const size_t points = static_cast<size_t>(D);
  std::fill(cur, cur + 6 * (points + 9), 0.0);
  for (int q = 0; q < 16; ++q) {
    double* r = &cur[6 * static_cast<size_t>(ring_lattice_point(N, d.i0 + q % 4, d.j0 + q / 4))];
    for (int c = first; c < last; ++c) r[c] += w[c][q];
  }
  int rows = 2 * N + 17;
  for (int step = 0; step <= d.k; ++step) {
    std::fill(prev, prev + 6 * points, 0.0);
    for (int row = 0; row < rows; ++row) {
      const double* r = &cur[6 * static_cast<size_t>(row)];
      bool any = false;
      for (int c = first; c < last; ++c) any |= r[c] != 0.0;
      if (!any) continue;
      for (int e = S.begin[static_cast<size_t>(row)]; e < S.begin[static_cast<size_t>(row) + 1];
           ++e) {
        double* p = &prev[6 * static_cast<size_t>(S.source[static_cast<size_t>(e)])];
        const double x = S.weight[static_cast<size_t>(e)];
        for (int c = first; c < last; ++c) p[c] += x * r[c];
      }
    }
    std::swap(cur, prev);
    rows = D;
  }
  const double d1 = std::ldexp(1.0, d.k + 1);
  const double scale[6] = {1, d1, d1, d1 * d1, d1 * d1, d1 * d1};
  for (int i = 0; i < D; ++i)
    for (int c = first; c < last; ++c) out[c][i] = cur[6 * static_cast<size_t>(i) + c] * scale[c];
}

/// Values [first, last) of quarter_weights at a descent summed over the quarter's 16 lattice
/// points (`point(i, j, x)` fills lattice point (i, j) of the descent's level), derivatives per
/// the quad's parameters.
template <class Point>
void quarter_sum(const RingSubdivision& S, const Descent& d, int first, int last,
                 const Point& point, double out[6][3]) {
  double w[6][16];
  quarter_weights(S, d, w);
  for (int c = first; c < last; ++c) out[c][0] = out[c][1] = out[c][2] = 0;
  for (int q = 0; q < 16; ++q) {
    double x[3];
    point(d.i0 + q % 4, d.j0 + q / 4, x);
    for (int c = first; c < last; ++c)
      for (int j = 0; j < 3; ++j) out[c][j] += w[c][q] * x[j];
  }
  const double d1 = std::ldexp(1.0, d.k + 1);
  const double scale[6] = {1, d1, d1, d1 * d1, d1 * d1, d1 * d1};
  for (int c = first; c < last; ++c)
    for (int j = 0; j < 3; ++j) out[c][j] *= scale[c];
}

/// Values [first, last) of quarter_weights at a descent applied to ring points R (#2N+8 by 3):
/// the ring subdivided forward, then the quarter's 16 points.
void carry_forward(const RingSubdivision& S, const Descent& d, const double* R, int first, int last,
                   double out[6][3]) {
  const int N = S.valence, D = 2 * N + 8;
  std::array<double, size_t{3} * kMaxExactPoints> buffer_a, buffer_b;
  double* cur = buffer_a.data();
  double* next = buffer_b.data();
  std::copy(R, R + 3 * static_cast<size_t>(D), cur);
  for (int step = 0; step < d.k; ++step) {
    for (int row = 0; row < D; ++row) S.apply_row(row, cur, &next[3 * static_cast<size_t>(row)]);
    std::swap(cur, next);
  }
  quarter_sum(
      S, d, first, last,
      [&](int i, int j, double x[3]) { S.apply_row(ring_lattice_point(N, i, j), cur, x); }, out);
}

/// RingSubdivision::at_c: c's limit point (the position after kMaxSteps steps, which the closed
/// form (N^2 c + 4 sum e_i + sum f_i) / (N (N + 5)) gives for N >= 3 to rounding, and which is
/// also right for valence 2), and the derivatives at the conditioned depth.
void fill_weights_at_c(RingSubdivision& S) {
  const int D = 2 * S.valence + 8;
  Descent conditioned;
  conditioned.k = S.conditioned_steps;
  double out[6][kMaxExactPoints];
  carry_back(S, conditioned, 1, 6, out);
  Descent deepest;
  deepest.k = kMaxSteps;
  carry_back(S, deepest, 0, 1, out);
  S.at_c.resize(6 * static_cast<size_t>(D));
  for (int c = 0; c < 6; ++c)
    std::copy(out[c], out[c] + D, S.at_c.begin() + static_cast<ptrdiff_t>(c) * D);
}

}  // namespace

void exact_corner_basis(const RingSubdivision& S, double s, double t, double* wP, double* wDs,
                        double* wDt, double* wDss, double* wDst, double* wDtt) {
  const int N = S.valence, D = 2 * N + 8;
  const int values = wDss && wDst && wDtt ? 6 : 3;
  double out[6][kMaxExactPoints];
  const Descent d = descend(s, t);
  const int steps = S.conditioned_steps;
  if (d.k <= steps) {
    carry_back(S, d, 0, values, out);
  } else {
    // Near c: the position where it is, the derivatives where they are still conditioned.
    for (int c = 0; c < values; ++c)
      std::copy(&S.at_c[static_cast<size_t>(c) * static_cast<size_t>(D)],
                &S.at_c[static_cast<size_t>(c + 1) * static_cast<size_t>(D)], out[c]);
    if (!d.at_c) carry_back(S, d, 0, 1, out);
  }
  double* dst[6] = {wP, wDs, wDt, wDss, wDst, wDtt};
  for (int c = 0; c < values; ++c) std::copy(out[c], out[c] + D, dst[c]);
}

void exact_corner_evaluate(const RingSubdivision& S, double s, double t, const double* R,
                           double out[6][3], bool second) {
  const int N = S.valence, D = 2 * N + 8;
  const int values = second ? 6 : 3;
  const Descent d = descend(s, t);
  const int steps = S.conditioned_steps;
  if (d.k <= steps) {
    carry_forward(S, d, R, 0, values, out);
    return;
  }
  // Near c (as exact_corner_basis): the weights at c, then the position where it is.
  for (int c = 0; c < values; ++c) {
    out[c][0] = out[c][1] = out[c][2] = 0;
    const double* w = &S.at_c[static_cast<size_t>(c) * static_cast<size_t>(D)];
    for (int i = 0; i < D; ++i)
      for (int j = 0; j < 3; ++j) out[c][j] += w[i] * R[3 * i + j];
  }
  if (!d.at_c) carry_forward(S, d, R, 0, 1, out);
}

void exact_corner_evaluate_stepped(const RingSubdivision& S, double s, double t, const double* L,
                                   int levels, double out[6][3], bool second) {
  const int values = second ? 6 : 3;
  const size_t stride = 3 * static_cast<size_t>(2 * S.valence + 17);
  s = std::clamp(s, 0.0, 1.0);
  t = std::clamp(t, 0.0, 1.0);
  // Steps already taken: level l of L is the ring after l + 1 steps (its first 2N + 8 points)
  // with the lattice of the quarters that step makes.
  int k = 0;
  while (std::max(s, t) < 0.5 && k + 1 < levels) s *= 2, t *= 2, ++k;
  const double* lattice = L + stride * static_cast<size_t>(k);
  const double d1 = std::ldexp(1.0, k + 1);
  const double scale[6] = {1, d1, d1, d1 * d1, d1 * d1, d1 * d1};
  if (std::max(s, t) < 0.5) {
    // Nearer c than the stored levels: the last level's ring at twice the parameters.
    exact_corner_evaluate(S, 2 * s, 2 * t, lattice, out, second);
    for (int c = 1; c < values; ++c)
      for (int j = 0; j < 3; ++j) out[c][j] *= scale[c];
    return;
  }
  Descent d = descend(s, t);  // one of the three regular quarters of this level
  d.k = k;
  quarter_sum(
      S, d, 0, values,
      [&](int i, int j, double x[3]) {
        const double* p = &lattice[3 * static_cast<size_t>(ring_lattice_point(S.valence, i, j))];
        x[0] = p[0], x[1] = p[1], x[2] = p[2];
      },
      out);
}

}  // namespace ptf
