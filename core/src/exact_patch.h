// Exact evaluation of the Catmull-Clark limit surface on a quad with one smooth interior
// extraordinary corner (Stam 1998's setting, evaluated by subdividing the corner's ring instead of
// through its eigenbasis), so that such corners need no deep adaptive isolation: OpenSubdiv's
// Gregory end caps approximate the surface there (3e-4 of the diagonal off inside the last 2^-8
// at depth 8), this is the surface itself, whatever the depth of the patch.
//
// The ring of a quad (c, e0, f0, e1) whose corner c has valence N, in this order (2N + 8 points):
//   0              c
//   1 .. N         e_i, c's edge neighbours, e_0 and e_1 the quad's, in the faces' winding order
//   N+1 .. 2N      f_i, the corner opposite c in face i = (c, e_i, f_i, e_{i+1})
//   2N+1 .. 2N+7   the 3x3 block of faces around the quad completed: with c at (1,1), e_0 at
//                  (2,1), f_0 at (2,2) and e_1 at (1,2) of a 4x4 lattice, the points (3,0), (3,1),
//                  (3,2), (3,3), (2,3), (1,3), (0,3)
// One subdivision step maps it to the same ring of the quad's corner quarter (c's child) plus
// the 9 points that complete the 5x5 lattice of the quad's other three quarters, which are
// regular bicubic patches. A point at (s, t) of the quad (c at (0,0), s toward e0, t toward e1)
// lies in one of those after k steps where 2^-(k+1) <= max(s, t) < 2^-k.
#pragma once

#include <cstddef>
#include <vector>

namespace ptf {

/// Highest valence evaluated exactly (the UV sphere's 64-segment poles): beyond it, a corner keeps
/// OpenSubdiv's Gregory patch.
constexpr int kMaxExactValence = 64;
/// Points of the largest exact patch's ring.
constexpr int kMaxExactPoints = 2 * kMaxExactValence + 8;

/// The subdivision step of the ring of a valence-N corner: row r of the 2N + 17 points after the
/// step is the weighted sum of entries [begin[r], begin[r + 1]) of the 2N + 8 points before it.
///
/// A corner on a boundary (the edge-only and edge-and-corner rules: boundary edges infinitely
/// sharp) has N edges and N - 1 faces: face `missing` of the ring (between e_missing and
/// e_missing+1, its two boundary neighbours) is absent, its f slot and the points beyond a boundary
/// side of the quad unused (weight 0). The crease rules apply along the boundary (vertices
/// 3/4 and 1/8 of their boundary neighbours, edges their midpoints), and the quarters beside it
/// are regular boundary patches (OpenSubdiv's phantom rows, P_-1 = 2 P_0 - P_1).
struct RingSubdivision {
  int valence = 0;
  int missing = -1;           ///< the absent face on a boundary, -1 for an interior corner
  bool boundary_e0 = false;   ///< the edge c-e_0 is a boundary (missing == N - 1)
  bool boundary_e1 = false;   ///< the edge c-e_1 is a boundary (missing == 1)
  int conditioned_steps = 0;  ///< steps within which derivatives stay well conditioned
  std::vector<int> begin;
  std::vector<int> source;
  std::vector<double> weight;
  /// Weights over the ring at c itself (6 by 2N + 8: position, then d/ds, d/dt, d2/ds2, d2/dsdt,
  /// d2/dt2): c's limit point, and the derivatives exact_corner_basis takes there.
  std::vector<double> at_c;

  /// The step for corners of valence N (2 <= N <= kMaxExactValence; valence 2: a vertex in two
  /// faces that share both its edges, as Suzanne has, or a boundary corner of one face), interior
  /// (missing = -1) or on a boundary (1 <= missing <= N - 1: face 0, the quad's, is present).
  static RingSubdivision make(int N, int missing = -1);
  int ring_points() const { return 2 * valence + 8; }
  /// Point `row` of the 2N + 17 after the step, from ring points R (#2N+8 by 3), into x.
  void apply_row(int row, const double* R, double x[3]) const {
    x[0] = x[1] = x[2] = 0;
    for (int e = begin[static_cast<size_t>(row)]; e < begin[static_cast<size_t>(row) + 1]; ++e) {
      const double* p = &R[3 * static_cast<size_t>(source[static_cast<size_t>(e)])];
      const double w = weight[static_cast<size_t>(e)];
      x[0] += w * p[0], x[1] += w * p[1], x[2] += w * p[2];
    }
  }
};

/// Weights over the ring (2N + 8 points, order above) of the limit position and its derivatives
/// at (s, t) in [0,1]^2 of the quad, c at (0, 0): derivatives along s and t. The second
/// derivatives are filled when the three pointers are not null. At c itself (nearer than 2^-64)
/// the position is c's limit point; nearer c than the depth where derivatives stay well
/// conditioned (15 to 32 steps, exact_patch.cpp) they are those at that depth: the parameter
/// derivatives are singular at c (they tend to 0 or infinity), their plane is not.
///   S  the valence's subdivision step
///   wP, wDs, wDt  #2N+8 weights each
void exact_corner_basis(const RingSubdivision& S, double s, double t, double* wP, double* wDs,
                        double* wDt, double* wDss = nullptr, double* wDst = nullptr,
                        double* wDtt = nullptr);

/// The same surface evaluated from the ring's points: position and derivatives at (s, t) as
/// exact_corner_basis weighs them, from the ring subdivided forward (cheaper than the weights when
/// only a point is wanted).
///   R    #2N+8 by 3 ring points
///   out  P, Ds, Dt, then (when `second`) Dss, Dst, Dtt
void exact_corner_evaluate(const RingSubdivision& S, double s, double t, const double* R,
                           double out[6][3], bool second);

/// The same from the ring's first steps, precomputed: level l of L holds the 2N + 17 points after
/// l + 1 steps (RingSubdivision's row order), the ring of each the next one steps from. A point
/// in the three regular quarters of a level is one bicubic patch of that level's points (the
/// levels cover all but 4^-levels of the quad); nearer c the last level's ring is subdivided on.
///   L       #levels*(2N+17) by 3 points
///   levels  >= 1
void exact_corner_evaluate_stepped(const RingSubdivision& S, double s, double t, const double* L,
                                   int levels, double out[6][3], bool second);

/// The lattice index of point (i, j) of the 5x5 lattice after a step (i, j in [0, 4], not (0, 0);
/// c's child at (1, 1)): an index into the 2N + 17 points of RingSubdivision's rows.
int ring_lattice_point(int N, int i, int j);

}  // namespace ptf
