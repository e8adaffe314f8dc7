// Limit surface construction and evaluation over OpenSubdiv Far (adaptive patches).
#include <opensubdiv/far/patchTableFactory.h>
#include <opensubdiv/far/primvarRefiner.h>
#include <opensubdiv/far/ptexIndices.h>
#include <opensubdiv/far/stencilTable.h>
#include <opensubdiv/far/topologyDescriptor.h>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>
#include <tbb/parallel_invoke.h>
#include <tbb/partitioner.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <mutex>
#include <string>
#include <vector>

#include "limit_surface_impl.h"
#include "make_error.h"
#include "ptframes/error.h"
#include "scalar_rules.h"

namespace ptf {
namespace {

namespace Sdc = OpenSubdiv::Sdc;

std::unique_ptr<Far::TopologyRefiner> make_refiner(const CageTopology& t,
                                                   std::vector<int>& crease_pairs,
                                                   std::vector<float>& crease_weights,
                                                   std::vector<int>& corner_ids,
                                                   std::vector<float>& corner_weights) {
  Sdc::Options sdc;
  // OpenSubdiv's default (VTX_BOUNDARY_NONE) silently turns boundary faces into holes: it is only
  // used when the cage asks for it.
  sdc.SetVtxBoundaryInterpolation(t.boundary == BoundaryInterpolation::EdgeAndCorner
                                      ? Sdc::Options::VTX_BOUNDARY_EDGE_AND_CORNER
                                  : t.boundary == BoundaryInterpolation::None
                                      ? Sdc::Options::VTX_BOUNDARY_NONE
                                      : Sdc::Options::VTX_BOUNDARY_EDGE_ONLY);
  sdc.SetCreasingMethod(t.crease_method == CreaseMethod::Chaikin ? Sdc::Options::CREASE_CHAIKIN
                                                                 : Sdc::Options::CREASE_UNIFORM);
  sdc.SetTriangleSubdivision(t.triangles == TriangleSubdivision::Smooth
                                 ? Sdc::Options::TRI_SUB_SMOOTH
                                 : Sdc::Options::TRI_SUB_CATMARK);
  sdc.SetFVarLinearInterpolation(Sdc::Options::FVAR_LINEAR_ALL);

  Far::TopologyDescriptor desc;
  desc.numVertices = t.vertex_count;
  desc.numFaces = t.face_count();
  desc.numVertsPerFace = t.face_sizes.data();
  desc.vertIndicesPerFace = t.face_vertices.data();
  for (const EdgeSharpness& e : t.edge_sharpness) {
    crease_pairs.push_back(e.v0);
    crease_pairs.push_back(e.v1);
    crease_weights.push_back(e.sharpness);
  }
  for (const VertexSharpness& c : t.vertex_sharpness) {
    corner_ids.push_back(c.vertex);
    corner_weights.push_back(c.sharpness);
  }
  // Pinched vertices are infinitely sharp corners (cage.h): after the cage's own tags, since the
  // last tag of a vertex is the one OpenSubdiv keeps.
  for (const int v : pinched_vertices(t)) {
    corner_ids.push_back(v);
    corner_weights.push_back(Sdc::Crease::SHARPNESS_INFINITE);
  }
  desc.numCreases = static_cast<int>(crease_weights.size());
  desc.creaseVertexIndexPairs = crease_pairs.data();
  desc.creaseWeights = crease_weights.data();
  desc.numCorners = static_cast<int>(corner_weights.size());
  desc.cornerVertexIndices = corner_ids.data();
  desc.cornerWeights = corner_weights.data();
  desc.numHoles = static_cast<int>(t.holes.size());
  desc.holeIndices = t.holes.data();

  using Factory = Far::TopologyRefinerFactory<Far::TopologyDescriptor>;
  Far::TopologyRefiner* refiner = Factory::Create(desc, Factory::Options(Sdc::SCHEME_CATMARK, sdc));
  if (!refiner) throw Error(ErrorCode::NonManifold, "OpenSubdiv rejected the affector topology");
  return std::unique_ptr<Far::TopologyRefiner>(refiner);
}

/// A level's masks while they are recorded.
struct RecordingMasks {
  LevelMasks* masks;
  int open = -1;             ///< child whose entries are being recorded
  bool interleaved = false;  ///< a child's entries were not contiguous (never seen with Catmark)
};

/// Adapters that let Far::PrimvarRefiner "interpolate" indices: a source names its control point,
/// a destination records the weights it is given.
struct RecordedPoint {
  int index;
};
struct RecordedLevel {
  int first;  ///< index of the level's first vertex over all levels
  RecordedPoint operator[](int i) const { return {first + i}; }
};
struct RecordingPoint {
  RecordingMasks* rec;
  int child;  ///< within the level
  int index;  ///< over all levels
  void Clear() {
    rec->open = child;
    LevelMasks& m = *rec->masks;
    m.begin[child] = m.end[child] = static_cast<int>(m.source.size());
  }
  void add(int source, double w) {
    if (rec->open != child) rec->interleaved = true;
    LevelMasks& m = *rec->masks;
    m.source.push_back(source);
    m.weight.push_back(w);
    m.end[child] = static_cast<int>(m.source.size());
  }
  void AddWithWeight(const RecordedPoint& p, double w) { add(p.index, w); }
  void AddWithWeight(const RecordingPoint& p, double w) { add(p.index, w); }
};
struct RecordingLevel {
  RecordingMasks* rec;
  int first;
  RecordingPoint operator[](int i) { return {rec, i, first + i}; }
};

/// Records the subdivision masks of every refinement level from Far::PrimvarRefiner itself, so the
/// rules (creases, boundaries) are OpenSubdiv's; with them, control points are refined level by
/// level (a few weights per point, where stencils flattened over the cage carry up to 2N+8 around a
/// valence-N vertex) and stencils are factorized only for the points a deformer reads.
std::vector<LevelMasks> record_masks(const Far::TopologyRefiner& refiner) {
  Far::PrimvarRefinerReal<double> primvar(refiner);
  std::vector<LevelMasks> levels;
  int parents_first = 0;
  for (int level = 1; level <= refiner.GetMaxLevel(); ++level) {
    const int first = parents_first + refiner.GetLevel(level - 1).GetNumVertices();
    const int children = refiner.GetLevel(level).GetNumVertices();
    LevelMasks masks;
    masks.first = first;
    masks.begin.assign(static_cast<size_t>(children), -1);
    masks.end.assign(static_cast<size_t>(children), -1);
    // About 5 weights per child on Catmark (face points 3-4, edge points 6, vertex points 2n+1):
    // reserving skips most regrowth of the level's largest arrays. The capacity is kept, not
    // shrunk to fit (a copy of every mask and the page faults of the copy: the body's build 1.9
    // against 1.5 ms): pages of it never written are never backed by memory.
    masks.source.reserve(8 * static_cast<size_t>(children));
    masks.weight.reserve(8 * static_cast<size_t>(children));
    RecordingMasks rec{&masks};
    RecordedLevel parents{parents_first};
    RecordingLevel recorder{&rec, first};
    primvar.Interpolate(level, parents, recorder);
    if (rec.interleaved)
      throw make_error(ErrorCode::DegenerateGeometry,  // never seen: refuse rather than guess
                       "OpenSubdiv interleaved the subdivision masks of refinement level ", level);

    // Face points depend on the level above only; edge and vertex points also on face points of
    // their own level, so those come second.
    std::vector<int> from_level;
    for (int c = 0; c < children; ++c) {
      if (masks.begin[static_cast<size_t>(c)] < 0)
        throw make_error(ErrorCode::DegenerateGeometry, "OpenSubdiv left refined vertex ", c,
                         " of level ", level, " undefined");
      bool own_level = false;
      for (int e = masks.begin[static_cast<size_t>(c)]; e < masks.end[static_cast<size_t>(c)]; ++e)
        own_level |= masks.source[static_cast<size_t>(e)] >= first;
      (own_level ? from_level : masks.order).push_back(c);
    }
    masks.from_parents = static_cast<int>(masks.order.size());
    std::vector<char> first_pass(static_cast<size_t>(children), 0);
    for (int c : masks.order) first_pass[static_cast<size_t>(c)] = 1;
    for (int c : from_level)
      for (int e = masks.begin[static_cast<size_t>(c)]; e < masks.end[static_cast<size_t>(c)];
           ++e) {
        const int src = masks.source[static_cast<size_t>(e)];
        if (src >= first && !first_pass[static_cast<size_t>(src - first)])
          throw make_error(ErrorCode::DegenerateGeometry, "a subdivision mask of level ", level,
                           " depends on an edge or vertex point of its own level");
      }
    masks.order.insert(masks.order.end(), from_level.begin(), from_level.end());
    levels.push_back(std::move(masks));
    parents_first = first;
  }
  return levels;
}

}  // namespace

void LimitSurfaceOptions::validate() const {
  if (isolation_level < 1 || isolation_level > 10)
    throw make_error(ErrorCode::OutOfRange, "isolation level ", isolation_level,
                     " is outside [1, 10]");
  if (smooth_level < 1 || smooth_level > isolation_level)
    throw make_error(ErrorCode::OutOfRange, "smooth isolation level ", smooth_level,
                     " is outside [1, isolation level]");
}

namespace {
std::shared_ptr<const LimitSurface> build(const CageTopology& topology,
                                          const LimitSurfaceOptions& options);
}  // namespace

std::shared_ptr<const LimitSurface> LimitSurface::create(const CageTopology& topology,
                                                         const LimitSurfaceOptions& options) {
  validate_topology(topology);
  return build(topology, options);
}

std::shared_ptr<const LimitSurface> LimitSurfaceCache::find(const CageTopology& t,
                                                            const LimitSurfaceOptions& o) {
  std::shared_ptr<const LimitSurface> found;
  for (auto it = surfaces_.begin(); it != surfaces_.end();) {
    std::shared_ptr<const LimitSurface> s = it->lock();
    if (!s) {
      it = surfaces_.erase(it);
      continue;
    }
    if (!found && s->options() == o && s->topology() == t) found = std::move(s);
    ++it;
  }
  return found;
}

std::shared_ptr<const LimitSurface> LimitSurfaceCache::get(const CageTopology& topology,
                                                           const LimitSurfaceOptions& options) {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    if (std::shared_ptr<const LimitSurface> s = find(topology, options)) return s;
  }
  // Built outside the lock; if another thread built the same surface meanwhile, its one is kept
  // and shared, so every caller ends up with the same object. A live surface's topology was
  // validated when it was built, so only a new one validates.
  std::shared_ptr<const LimitSurface> built = LimitSurface::create(topology, options);
  std::lock_guard<std::mutex> lock(mutex_);
  if (std::shared_ptr<const LimitSurface> s = find(topology, options)) return s;
  surfaces_.push_back(built);
  return built;
}

size_t LimitSurfaceCache::live_count() const {
  std::lock_guard<std::mutex> lock(mutex_);
  size_t n = 0;
  for (const auto& w : surfaces_) n += w.expired() ? 0 : 1;
  return n;
}

namespace {
/// Whether some vertex ends exactly one infinitely sharp edge and is no sharp corner (a dart).
/// OpenSubdiv isolates darts to the smooth level, and the limit point at a dart converges only
/// as deep as that (catmark_inf_crease1: 1.7e-5 of the diagonal off at 8, 6e-6 at 9, against
/// Bfr at 10): a cage with one is isolated to depth 10 everywhere.
bool has_dart(const CageTopology& t) {
  std::vector<int> sharp_edges(static_cast<size_t>(t.vertex_count), 0);
  for (const EdgeSharpness& e : t.edge_sharpness)
    if (Sdc::Crease::IsInfinite(e.sharpness)) {
      ++sharp_edges[static_cast<size_t>(e.v0)];
      ++sharp_edges[static_cast<size_t>(e.v1)];
    }
  for (const VertexSharpness& c : t.vertex_sharpness)
    if (Sdc::Crease::IsInfinite(c.sharpness)) sharp_edges[static_cast<size_t>(c.vertex)] = 0;
  return std::find(sharp_edges.begin(), sharp_edges.end(), 1) != sharp_edges.end();
}

/// The isolation depth of sharp features: the option, or ceil of the largest finite sharpness
/// when that is deeper (a semi-sharp feature is exact at that depth), at most 10; 10 with a dart.
int sharp_level(const CageTopology& t, const LimitSurfaceOptions& options) {
  float s = 0;
  for (const EdgeSharpness& e : t.edge_sharpness)
    if (!Sdc::Crease::IsInfinite(e.sharpness)) s = std::max(s, e.sharpness);
  for (const VertexSharpness& c : t.vertex_sharpness)
    if (!Sdc::Crease::IsInfinite(c.sharpness)) s = std::max(s, c.sharpness);
  if (has_dart(t)) return 10;
  return std::max(options.isolation_level, std::min(10, static_cast<int>(std::ceil(s))));
}

/// How deep smooth extraordinary vertices are isolated when all of them are evaluated exactly:
/// level 2 separates every two of them (a triangle's centre from its corners), so that each end
/// cap there has one extraordinary corner, which exact_patch.h evaluates.
constexpr int kExactIsolation = 2;

/// How deep the deeper copy of a cage above LimitSurfaceImpl::kShallowValence is isolated (or the
/// smooth level, if shallower; LimitSurfaceImpl::deeper): deep enough that a skin dense near a
/// valence-64 pole reads small regular patches (BM_DeformPlacement, UV sphere, a vertex within 1/8
/// of a face of an extraordinary vertex against one on a regular patch: 1.30 times at depth 8, 1.28
/// at 6, 1.62 at 5, 4.6 at 4), where each level deeper added a sixth of the refined points (UV
/// sphere: 30,672 control points at 6, 43,220 at 8; its surface built in 25 % less time).
constexpr int kDeepIsolation = 6;

/// Whether every smooth irregular feature of a cage (what OpenSubdiv isolates only to the
/// secondary level) is likely a smooth extraordinary vertex (inside or on a boundary) that
/// exact_patch.h evaluates: no hole, no infinitely sharp tag or pinched vertex (inf-sharp
/// irregular features), no boundary under the rule that turns boundary faces into holes, no
/// non-manifold edge. Returns the cage's highest valence or face size (an n-gon's centre has
/// valence n) when so, -1 otherwise. The build checks the patches themselves afterwards
/// (find_exact_patches).
int smooth_features_valence(const CageTopology& t) {
  if (!t.holes.empty() || !pinched_vertices(t).empty()) return -1;
  for (const EdgeSharpness& e : t.edge_sharpness)
    if (Sdc::Crease::IsInfinite(e.sharpness)) return -1;
  for (const VertexSharpness& c : t.vertex_sharpness)
    if (Sdc::Crease::IsInfinite(c.sharpness)) return -1;
  std::vector<uint64_t> edges;
  edges.reserve(t.face_vertices.size());
  std::vector<int> faces_at(static_cast<size_t>(t.vertex_count), 0);
  int valence = 0;
  size_t offset = 0;
  for (const int n : t.face_sizes) {
    valence = std::max(valence, n);
    for (int k = 0; k < n; ++k) {
      const uint64_t a = static_cast<uint32_t>(t.face_vertices[offset + static_cast<size_t>(k)]);
      const uint64_t b =
          static_cast<uint32_t>(t.face_vertices[offset + static_cast<size_t>((k + 1) % n)]);
      edges.push_back(std::min(a, b) << 32 | std::max(a, b));
      ++faces_at[static_cast<size_t>(a)];
    }
    offset += static_cast<size_t>(n);
  }
  std::sort(edges.begin(), edges.end());
  std::vector<int> boundary_edges(static_cast<size_t>(t.vertex_count), 0);
  for (size_t i = 0; i < edges.size();) {
    size_t j = i;
    while (j < edges.size() && edges[j] == edges[i]) ++j;
    if (j - i > 2) return -1;
    if (j - i == 1) {
      ++boundary_edges[static_cast<size_t>(edges[i] >> 32)];
      ++boundary_edges[static_cast<size_t>(edges[i] & 0xffffffffu)];
    }
    i = j;
  }
  for (size_t v = 0; v < faces_at.size(); ++v) {
    if (boundary_edges[v] != 0 && t.boundary == BoundaryInterpolation::None) return -1;
    valence = std::max(valence, faces_at[v]);
  }
  return valence;
}

/// Position of v in a face's vertices, or -1.
int position_in(Far::ConstIndexArray fv, int v) {
  for (int i = 0; i < fv.size(); ++i)
    if (fv[i] == v) return i;
  return -1;
}

/// The child face of `face` (level `level`) holding vertices a and b of level + 1, or -1.
int child_face_with(const Far::TopologyRefiner& R, int level, int face, int a, int b) {
  const Far::TopologyLevel& child = R.GetLevel(level + 1);
  for (const Far::Index cf : R.GetLevel(level).GetFaceChildFaces(face)) {
    if (cf < 0) continue;
    const Far::ConstIndexArray fv = child.GetFaceVertices(cf);
    if (position_in(fv, a) >= 0 && position_in(fv, b) >= 0) return cf;
  }
  return -1;
}

/// The face of the refined level a patch covers and its corners in the patch's order ((0,0),
/// (1,0), (1,1), (0,1)), found by descending from the patch's ptex face through the quadrants its
/// parameter names; false where a vertex on the way was not refined.
bool patch_face(const Far::TopologyRefiner& R, const LimitSurfaceImpl& m,
                const Far::PatchParam& param, int& level, int& face, int V[4]) {
  const int ptex = param.GetFaceId();
  const int f = m.ptex_to_face[static_cast<size_t>(ptex)];
  const Far::TopologyLevel& L0 = R.GetLevel(0);
  const Far::ConstIndexArray fv = L0.GetFaceVertices(f);
  const int n = fv.size();
  level = 0;
  face = f;
  if (n == 4) {
    for (int k = 0; k < 4; ++k) V[k] = fv[k];
  } else {
    if (R.GetMaxLevel() < 1) return false;
    const int k = m.ptex_sub[static_cast<size_t>(ptex)];
    const int a = fv[k], b = fv[(k + 1) % n], p = fv[(k + n - 1) % n];
    const Far::Index ab = L0.FindEdge(a, b), pa = L0.FindEdge(p, a);
    if (ab < 0 || pa < 0) return false;
    V[0] = L0.GetVertexChildVertex(a);
    V[1] = L0.GetEdgeChildVertex(ab);
    V[2] = L0.GetFaceChildVertex(f);
    V[3] = L0.GetEdgeChildVertex(pa);
    face = child_face_with(R, 0, f, V[0], V[2]);
    level = 1;
  }
  const int below = param.GetDepth() - level;
  for (int j = 1; j <= below; ++j) {
    if (face < 0 || level + 1 > R.GetMaxLevel()) return false;
    for (int g = 0; g < 4; ++g)
      if (V[g] < 0) return false;
    const int ub = (param.GetU() >> (below - j)) & 1, vb = (param.GetV() >> (below - j)) & 1;
    const Far::TopologyLevel& L = R.GetLevel(level);
    // The 3x3 lattice of the face's children: corners, edge midpoints, centre.
    int lattice[3][3];  // [y][x]
    const int corner_at[4][2] = {{0, 0}, {2, 0}, {2, 2}, {0, 2}};
    for (int g = 0; g < 4; ++g) {
      lattice[corner_at[g][1]][corner_at[g][0]] = L.GetVertexChildVertex(V[g]);
      const Far::Index e = L.FindEdge(V[g], V[(g + 1) % 4]);
      if (e < 0) return false;
      const int mx = (corner_at[g][0] + corner_at[(g + 1) % 4][0]) / 2;
      const int my = (corner_at[g][1] + corner_at[(g + 1) % 4][1]) / 2;
      lattice[my][mx] = L.GetEdgeChildVertex(e);
    }
    lattice[1][1] = L.GetFaceChildVertex(face);
    const int next[4] = {lattice[vb][ub], lattice[vb][ub + 1], lattice[vb + 1][ub + 1],
                         lattice[vb + 1][ub]};
    for (int g = 0; g < 4; ++g) V[g] = next[g];
    if (V[0] < 0 || V[2] < 0) return false;
    face = child_face_with(R, level, face, V[0], V[2]);
    ++level;
  }
  return face >= 0 && V[0] >= 0 && V[1] >= 0 && V[2] >= 0 && V[3] >= 0;
}

/// The ring (exact_patch.h order, vertex indices of `level`) of a face with corners V (patch
/// order) when exactly one corner is extraordinary and smooth (inside, or on a boundary under the
/// crease rule) and nothing else in the ring is creased, a boundary or a hole; false otherwise.
/// On a boundary, `missing` is the ring's absent face (RingSubdivision) and the ring's slots
/// beyond the boundary hold the corner itself (their weight is 0); -1 inside.
bool gather_ring(const Far::TopologyLevel& L, int face, const int V[4], int& corner, int& valence,
                 int& missing, std::vector<int>& ring) {
  auto faces_of = [&](int v) { return L.GetVertexFaces(v).size(); };
  auto edges_of = [&](int v) { return L.GetVertexEdges(v).size(); };
  auto interior_regular = [&](int v) {
    return !L.IsVertexBoundary(v) && !L.IsVertexNonManifold(v) && faces_of(v) == 4 &&
           edges_of(v) == 4;
  };
  auto boundary_regular = [&](int v) {
    return L.IsVertexBoundary(v) && !L.IsVertexNonManifold(v) && faces_of(v) == 2 &&
           edges_of(v) == 3;
  };
  corner = -1;
  for (int g = 0; g < 4; ++g)
    if (!interior_regular(V[g]) && !boundary_regular(V[g])) {
      if (corner >= 0) return false;
      corner = g;
    }
  if (corner < 0) return false;
  const int c = V[corner];
  if (L.IsVertexNonManifold(c)) return false;
  const bool boundary = L.IsVertexBoundary(c);
  const int k = faces_of(c);  // faces around c
  const int N = edges_of(c);
  if (N < 2 || N > kMaxExactValence || k != (boundary ? N - 1 : N)) return false;
  auto cyclic = [&](int f, std::initializer_list<int> vs) {
    const Far::ConstIndexArray fv = L.GetFaceVertices(f);
    if (fv.size() != 4) return false;
    const int p = position_in(fv, *vs.begin());
    if (p < 0) return false;
    int i = 0;
    for (const int v : vs)
      if (fv[(p + i++) % 4] != v) return false;
    return true;
  };
  const Far::ConstIndexArray fv0 = L.GetFaceVertices(face);
  if (fv0.size() != 4) return false;
  const int p0 = position_in(fv0, c);
  if (p0 < 0) return false;
  // e, f and the faces by their index relative to the quad's (face 0), modulo N; slots beyond a
  // boundary hold c.
  std::vector<int> e(static_cast<size_t>(N), c), f(static_cast<size_t>(N), c),
      faces(static_cast<size_t>(N), -1);
  e[0] = fv0[(p0 + 1) % 4], f[0] = fv0[(p0 + 2) % 4];
  const int quad_e1 = fv0[(p0 + 3) % 4];
  e[static_cast<size_t>(1 % N)] = quad_e1;
  // The corners must be the face's in its winding order, the patch's (0,0)..(0,1) being that.
  if (e[0] != V[(corner + 1) % 4] || f[0] != V[(corner + 2) % 4] || quad_e1 != V[(corner + 3) % 4])
    return false;
  faces[0] = face;
  // The quads around c with their vertices after, opposite and before c, read once: the fan walk
  // below looks each face up among them (around a valence-64 pole, reading every face's vertices
  // at each step was most of the surface's end-cap search).
  struct FanFace {
    int face, after, opposite, before;
  };
  std::vector<FanFace> fan;
  fan.reserve(static_cast<size_t>(k));
  for (const Far::Index g : L.GetVertexFaces(c)) {
    const Far::ConstIndexArray fv = L.GetFaceVertices(g);
    const int p = position_in(fv, c);
    if (fv.size() != 4 || p < 0) continue;
    fan.push_back({g, fv[(p + 1) % 4], fv[(p + 2) % 4], fv[(p + 3) % 4]});
  }
  // The fan by the vertex after c and by the one before it, sorted, so that each step of the
  // walk is a binary search (a linear one per step made the walk quadratic in the valence).
  std::vector<std::pair<int, int>> by_after, by_before;  // (vertex, index into fan)
  by_after.reserve(fan.size());
  by_before.reserve(fan.size());
  for (size_t i = 0; i < fan.size(); ++i) {
    by_after.emplace_back(fan[i].after, static_cast<int>(i));
    by_before.emplace_back(fan[i].before, static_cast<int>(i));
  }
  std::sort(by_after.begin(), by_after.end());
  std::sort(by_before.begin(), by_before.end());
  // The face around c other than not_face whose vertex after c (forward) or before c (backward)
  // is v: the next face of the fan that way, its corner opposite c and its other edge's end.
  auto next_face = [&](int v, int not_face, bool forward, int& g_out, int& f_out, int& e_out) {
    const std::vector<std::pair<int, int>>& by = forward ? by_after : by_before;
    for (auto it = std::lower_bound(by.begin(), by.end(), std::make_pair(v, -1));
         it != by.end() && it->first == v; ++it) {
      const FanFace& q = fan[static_cast<size_t>(it->second)];
      if (q.face == not_face) continue;
      g_out = q.face, f_out = q.opposite, e_out = forward ? q.before : q.after;
      return true;
    }
    return false;
  };
  // Forward from the quad: faces 1, 2, ... (all of them inside; up to the boundary on one).
  int after = 0;
  int edge = quad_e1;
  while (after + 1 < k) {
    int g = -1, fo = -1, en = -1;
    if (!next_face(edge, faces[static_cast<size_t>(after)], true, g, fo, en)) break;
    ++after;
    faces[static_cast<size_t>(after)] = g, f[static_cast<size_t>(after)] = fo;
    if (after + 1 < N) e[static_cast<size_t>(after) + 1] = en;
    edge = en;
  }
  int before = 0;
  if (boundary) {
    // Backward from the quad: faces N-1, N-2, ...
    edge = e[0];
    int prev = face;
    while (after + before + 1 < k) {
      int g = -1, fo = -1, en = -1;
      if (!next_face(edge, prev, false, g, fo, en)) break;
      ++before;
      const size_t r = static_cast<size_t>(N - before);
      faces[r] = g, f[r] = fo, e[r] = en;
      edge = en, prev = g;
    }
    missing = after + 1;
  } else {
    missing = -1;
    if (edge != e[0]) return false;  // the walk closes around an interior corner
  }
  if (after + before + 1 != k) return false;
  const bool side0 = boundary && before == 0, side1 = boundary && after == 0;
  // The faces completing the 3x3 block around the quad (none beyond a boundary side), and the
  // points they add.
  auto face_with = [&](int around, int a, int b, int not_face) {
    for (const Far::Index g : L.GetVertexFaces(around)) {
      const Far::ConstIndexArray fv = L.GetFaceVertices(g);
      if (g != not_face && fv.size() == 4 && position_in(fv, a) >= 0 && position_in(fv, b) >= 0)
        return static_cast<int>(g);
    }
    return -1;
  };
  auto opposite = [&](int g, int v) {
    const Far::ConstIndexArray fv = L.GetFaceVertices(g);
    return fv[(position_in(fv, v) + 2) % 4];
  };
  const int e1 = quad_e1, f1 = f[static_cast<size_t>(1 % N)], fl = f[static_cast<size_t>(N - 1)];
  int o[7] = {c, c, c, c, c, c, c};
  std::vector<int> outer;
  const int B = face_with(e[0], f[0], e[0], face);
  if (B < 0) return false;
  o[1] = opposite(B, f[0]), o[2] = opposite(B, e[0]);
  if (!side0) {
    const int A = face_with(e[0], fl, e[0], faces[static_cast<size_t>(N - 1)]);
    if (A < 0) return false;
    o[0] = opposite(A, e[0]);
    if (!cyclic(A, {fl, o[0], o[1], e[0]})) return false;
    outer.push_back(A);
  }
  const int C = face_with(f[0], o[2], f[0], B);
  if (C < 0) return false;
  o[3] = opposite(C, f[0]), o[4] = opposite(C, o[2]);
  const int D = face_with(f[0], e1, f[0], face);
  if (D < 0) return false;
  o[5] = opposite(D, f[0]);
  if (!side1) {
    const int E = face_with(e1, f1, e1, faces[static_cast<size_t>(1 % N)]);
    if (E < 0) return false;
    o[6] = opposite(E, e1);
    if (!cyclic(E, {f1, e1, o[5], o[6]})) return false;
    outer.push_back(E);
  }
  if (!cyclic(B, {e[0], o[1], o[2], f[0]}) || !cyclic(C, {f[0], o[2], o[3], o[4]}) ||
      !cyclic(D, {e1, f[0], o[4], o[5]}))
    return false;
  outer.insert(outer.end(), {B, C, D});
  // The quad's other corners: on the boundary exactly where its sides are.
  if (!(side0 ? boundary_regular(e[0]) : interior_regular(e[0])) ||
      !(side1 ? boundary_regular(e1) : interior_regular(e1)) || !interior_regular(f[0]))
    return false;
  // Smooth or crease rules only: the vertices whose vertex points a step computes, the edges
  // whose edge points it computes (those along the boundary being the boundary), no hole.
  auto vertex_ok = [&](int v, bool on_boundary) {
    return L.GetVertexSharpness(v) == 0.0f &&
           L.GetVertexRule(v) ==
               (on_boundary ? Sdc::Crease::RULE_CREASE : Sdc::Crease::RULE_SMOOTH);
  };
  if (!vertex_ok(c, boundary) || !vertex_ok(e[0], side0) || !vertex_ok(e1, side1) ||
      !vertex_ok(f[0], false))
    return false;
  auto edge_ok = [&](int a, int b, bool on_boundary) {
    const Far::Index ed = L.FindEdge(a, b);
    if (ed < 0 || L.IsEdgeNonManifold(ed)) return false;
    return on_boundary ? L.IsEdgeBoundary(ed)
                       : !L.IsEdgeBoundary(ed) && L.GetEdgeSharpness(ed) == 0.0f;
  };
  // c's own edges by their other end, sorted (FindEdge would scan c's N edges for each).
  std::vector<std::pair<int, int>> edge_to;
  edge_to.reserve(static_cast<size_t>(N));
  for (const Far::Index g : L.GetVertexEdges(c)) {
    const Far::ConstIndexArray ev = L.GetEdgeVertices(g);
    edge_to.emplace_back(ev[0] == c ? ev[1] : ev[0], g);
  }
  std::sort(edge_to.begin(), edge_to.end());
  for (int i = 0; i < N; ++i) {
    const int other = e[static_cast<size_t>(i)];
    const auto at = std::lower_bound(edge_to.begin(), edge_to.end(), std::make_pair(other, -1));
    const Far::Index ed = at != edge_to.end() && at->first == other ? at->second : -1;
    const bool on_boundary = boundary && (i == missing || i == (missing + 1) % N);
    if (ed < 0 || L.IsEdgeNonManifold(ed) ||
        (on_boundary ? !L.IsEdgeBoundary(ed)
                     : L.IsEdgeBoundary(ed) || L.GetEdgeSharpness(ed) != 0.0f))
      return false;
  }
  if ((!side0 && !edge_ok(fl, e[0], false)) || (!side1 && !edge_ok(e1, f1, false)) ||
      !edge_ok(e[0], f[0], false) || !edge_ok(f[0], e1, false) || !edge_ok(f[0], o[2], false) ||
      !edge_ok(f[0], o[4], false) || !edge_ok(e[0], o[1], side0) || !edge_ok(e1, o[5], side1))
    return false;
  for (const int g : faces)
    if (g >= 0 && L.IsFaceHole(g)) return false;
  for (const int g : outer)
    if (L.IsFaceHole(g)) return false;
  ring.clear();
  ring.push_back(c);
  ring.insert(ring.end(), e.begin(), e.end());
  ring.insert(ring.end(), f.begin(), f.end());
  ring.insert(ring.end(), o, o + 7);
  // Distinct points, but for the unused slots beyond a boundary, which repeat c.
  std::vector<int> used;
  for (size_t i = 1; i < ring.size(); ++i)
    if (ring[i] != c) used.push_back(ring[i]);
  const size_t unused = (missing >= 0 ? 1 : 0) + (side0 ? 1 : 0) + (side1 ? 1 : 0);
  std::sort(used.begin(), used.end());
  if (used.size() + 1 + unused != ring.size() ||
      std::adjacent_find(used.begin(), used.end()) != used.end())
    return false;
  valence = N;
  return true;
}

/// The control point index of each refiner level's first vertex.
std::vector<int> level_firsts(const Far::TopologyRefiner& R) {
  std::vector<int> first(static_cast<size_t>(R.GetNumLevels()), 0);
  for (int l = 1; l < R.GetNumLevels(); ++l)
    first[static_cast<size_t>(l)] =
        first[static_cast<size_t>(l - 1)] + R.GetLevel(l - 1).GetNumVertices();
  return first;
}

/// The face a patch parameter names and its ring, as patch_face and gather_ring find them (vertex
/// indices of `level`).
struct FoundRing {
  bool found = false;  ///< the face (patch_face), then its ring (gather_ring)
  int level = 0, face = -1, corner = -1, valence = 0, missing = -1;
  int V[4] = {-1, -1, -1, -1};  ///< the face's corners in the patch's order
  std::vector<int> ring;
  /// gather_ring over the face found.
  void gather(const Far::TopologyRefiner& R) {
    found = gather_ring(R.GetLevel(level), face, V, corner, valence, missing, ring);
  }
};

/// The face of a patch parameter (FoundRing::found: whether there is one). It only reads the
/// refiner and m's ptex tables, so patches are searched in parallel.
FoundRing face_of(const Far::TopologyRefiner& R, const LimitSurfaceImpl& m,
                  const Far::PatchParam& param) {
  FoundRing r;
  r.found = patch_face(R, m, param, r.level, r.face, r.V);
  return r;
}

/// The index in m.ring_steps of the step of valence N with absent face `missing`, made if new.
int ring_step(LimitSurfaceImpl& m, int N, int missing) {
  for (size_t k = 0; k < m.ring_steps.size(); ++k)
    if (m.ring_steps[k].valence == N && m.ring_steps[k].missing == missing)
      return static_cast<int>(k);
  m.ring_steps.push_back(RingSubdivision::make(N, missing));
  return static_cast<int>(m.ring_steps.size()) - 1;
}

/// Marks the surface's end caps (Gregory or bilinear) that are evaluated exactly and gathers their
/// rings. Returns whether every bilinear end cap, and every Gregory one shallower than
/// `min_depth`, is one (a bilinear end cap is no approximation of the surface at any depth). The
/// rings are searched in parallel (around the UV sphere's poles, a quarter of the surface's
/// build when serial), then numbered in patch order.
bool find_exact_patches(LimitSurfaceImpl& m, const Far::TopologyRefiner& R, int min_depth) {
  const Far::PatchTable& pt = *m.patches;
  const std::vector<int> level_first = level_firsts(R);
  m.exact_of_patch.assign(static_cast<size_t>(pt.GetNumPatchesTotal()), -1);
  m.exact_patches.clear();
  m.exact_points.clear();
  m.stepped_points = 0;
  m.ring_steps.clear();
  m.max_patch_points = 20;
  // The candidates: end caps, and the corners of one face that the edge-only rule keeps smooth,
  // which OpenSubdiv approximates with regular corner patches (exact for sharp corners only):
  // those with two neighbouring boundary sides.
  struct Candidate {
    int patch;  ///< global patch index
    Far::PatchParam param;
    bool bilinear_cap;
    int smooth_corner;  ///< a corner patch's corner (0..3), -1 for an end cap
  };
  std::vector<Candidate> candidates;
  int global = 0;
  for (int a = 0; a < pt.GetNumPatchArrays(); ++a) {
    const Far::PatchDescriptor::Type type = pt.GetPatchArrayDescriptor(a).GetType();
    const bool bilinear_cap = type == Far::PatchDescriptor::QUADS;
    const bool end_cap = type == Far::PatchDescriptor::GREGORY_BASIS || bilinear_cap;
    for (int j = 0; j < pt.GetNumPatches(a); ++j, ++global) {
      const Far::PatchParam param = pt.GetPatchParam(a, j);
      const int sides = param.GetBoundary();
      const bool corner_patch =
          type == Far::PatchDescriptor::REGULAR &&
          ((sides & 3) == 3 || (sides & 6) == 6 || (sides & 12) == 12 || (sides & 9) == 9);
      if (!end_cap && !corner_patch) continue;
      const int g = !corner_patch      ? -1
                    : (sides & 9) == 9 ? 0
                    : (sides & 3) == 3 ? 1
                    : (sides & 6) == 6 ? 2
                                       : 3;
      candidates.push_back({global, param, bilinear_cap, g});
    }
  }
  std::vector<FoundRing> rings(candidates.size());
  tbb::parallel_for(size_t(0), candidates.size(), [&](size_t i) {
    const Candidate& c = candidates[i];
    FoundRing r = face_of(R, m, c.param);
    if (c.smooth_corner >= 0) {
      // Only a corner the crease rule keeps smooth: a sharp one is the regular patch's.
      const int v = r.V[c.smooth_corner];
      if (!r.found || R.GetLevel(r.level).GetVertexFaces(v).size() != 1 ||
          R.GetLevel(r.level).GetVertexRule(v) != Sdc::Crease::RULE_CREASE) {
        rings[i].level = -1;  // not a candidate after all
        return;
      }
    }
    if (r.found) r.gather(R);
    rings[i] = std::move(r);
  });
  bool all = true;
  for (size_t i = 0; i < candidates.size(); ++i) {
    const Candidate& c = candidates[i];
    const FoundRing& r = rings[i];
    if (r.level < 0) continue;
    if (!r.found) {
      if (c.bilinear_cap || c.param.GetDepth() < min_depth) all = false;
      continue;
    }
    const int N = r.valence;
    const int step = ring_step(m, N, r.missing);
    m.exact_of_patch[static_cast<size_t>(c.patch)] = static_cast<int>(m.exact_patches.size());
    // Stepped levels only where the patch is large: one isolated deep covers 2^-depth of a face.
    const int levels = c.param.GetDepth() <= kExactIsolation ? LimitSurfaceImpl::kSteppedLevels : 0;
    m.exact_patches.push_back({N, r.corner, static_cast<int>(m.exact_points.size()),
                               m.refined_vertices + m.local_points + m.stepped_points, step,
                               levels});
    m.stepped_points += levels * (2 * N + 17);
    for (const int v : r.ring)
      m.exact_points.push_back(level_first[static_cast<size_t>(r.level)] + v);
    m.max_patch_points = std::max(m.max_patch_points, 2 * N + 8);
  }
  return all;
}

/// Roots every patch deeper than kExactIsolation in the exact patch of its depth-2 ancestor
/// (LimitSurfaceImpl::root_of_patch) where that ancestor's face has one smooth extraordinary
/// corner and nothing else irregular in its ring (gather_ring). Only for a surface whose end caps
/// are all exact (its deep patches are then the exact surface too). The ancestors are numbered
/// by ptex face and depth-2 cell (at most 4 x 4 per ptex face), their rings gathered in parallel.
void find_root_patches(LimitSurfaceImpl& m, const Far::TopologyRefiner& R) {
  const Far::PatchTable& pt = *m.patches;
  const int total = pt.GetNumPatchesTotal();
  const std::vector<int> level_first = level_firsts(R);
  m.root_of_patch.assign(static_cast<size_t>(total), -1);
  m.rooted_handles.assign(static_cast<size_t>(total), {});
  m.root_patches.clear();
  m.root_params.clear();
  constexpr int kCells = 1 << kExactIsolation;  // depth-2 cells per ptex face edge
  // Per ptex face and depth-2 cell: its ancestor parameter's index in `ancestors`, or -1.
  std::vector<int> cell_ancestor(m.ptex_to_face.size() * kCells * kCells, -1);
  std::vector<Far::PatchParam> ancestors;
  std::vector<int> patch_cell(static_cast<size_t>(total), -1);
  int global = 0, vert = 0;
  for (int a = 0; a < pt.GetNumPatchArrays(); ++a) {
    const int ncv = pt.GetPatchArrayDescriptor(a).GetNumControlVertices();
    for (int j = 0; j < pt.GetNumPatches(a); ++j, ++global, vert += ncv) {
      const Far::PatchParam param = pt.GetPatchParam(a, j);
      const int shift = param.GetDepth() - kExactIsolation;
      if (shift <= 0) continue;
      const int u = param.GetU() >> shift, v = param.GetV() >> shift;
      const size_t cell =
          (static_cast<size_t>(param.GetFaceId()) * kCells + static_cast<size_t>(v)) * kCells +
          static_cast<size_t>(u);
      if (cell_ancestor[cell] < 0) {
        cell_ancestor[cell] = static_cast<int>(ancestors.size());
        Far::PatchParam ancestor;
        ancestor.Set(param.GetFaceId(), static_cast<short>(u), static_cast<short>(v),
                     kExactIsolation, param.NonQuadRoot(), 0, 0, false);
        ancestors.push_back(ancestor);
      }
      patch_cell[static_cast<size_t>(global)] = cell_ancestor[cell];
      // Read only where the patch has a root (root_of_patch below).
      Far::PatchTable::PatchHandle& h = m.rooted_handles[static_cast<size_t>(global)];
      h.arrayIndex = a;
      h.patchIndex = global + total;
      h.vertIndex = vert;
    }
  }
  std::vector<FoundRing> rings(ancestors.size());
  tbb::parallel_for(size_t(0), ancestors.size(), [&](size_t i) {
    rings[i] = face_of(R, m, ancestors[i]);
    if (rings[i].found) rings[i].gather(R);
  });
  std::vector<int> root_of_ancestor(ancestors.size(), -1);
  for (size_t i = 0; i < ancestors.size(); ++i) {
    const FoundRing& r = rings[i];
    if (!r.found) continue;
    root_of_ancestor[i] = static_cast<int>(m.root_patches.size());
    m.root_patches.push_back({r.valence, r.corner, static_cast<int>(m.exact_points.size()), 0,
                              ring_step(m, r.valence, r.missing), 0});
    m.root_params.push_back(ancestors[i]);
    for (const int v : r.ring)
      m.exact_points.push_back(level_first[static_cast<size_t>(r.level)] + v);
    m.max_patch_points = std::max(m.max_patch_points, 2 * r.valence + 8);
  }
  for (size_t p = 0; p < patch_cell.size(); ++p)
    if (patch_cell[p] >= 0)
      m.root_of_patch[p] = root_of_ancestor[static_cast<size_t>(patch_cell[p])];
}

bool build_patches(LimitSurfaceImpl& m, int smooth_level, bool exact_end_caps);

/// Builds the surface of a validated topology.
std::shared_ptr<const LimitSurface> build(const CageTopology& topology,
                                          const LimitSurfaceOptions& options) {
  options.validate();
  auto surface = std::make_shared<LimitSurfaceImpl>();
  LimitSurfaceImpl& m = *surface;
  m.topology = topology;
  m.options = options;
  // Smooth extraordinary vertices are evaluated exactly (exact_patch.h). A cage whose smooth
  // irregular features all look like such gets OpenSubdiv's bilinear end caps, which only mark
  // where the exact patches go: Gregory end caps would cost their 20 local points' stencils, most
  // of the patch table's build (body 3.5 against 0.5 ms, UV sphere at depth 8 10.3 against 4.2),
  // and go unused. It is isolated around them only as deep as separates them (the bind needs no
  // more); above LimitSurfaceImpl::kShallowValence a deeper copy waits for the deformers that need
  // it (deeper()). Isolating the UV sphere to depth 6 at once took 4.9 of its 35.7 ms bind of a 40k
  // skin, 2.3 at depth 2: OpenSubdiv isolates every smooth extraordinary vertex to one depth, and
  // its 128 triangle centres (valence 3) were three quarters of the refined points. Should an end
  // cap not qualify after all (a non-manifold vertex, which OpenSubdiv isolates as a sharp
  // feature), it is built again with Gregory end caps (at depth 2 if it was shallow, else at the
  // smooth level), and then at the smooth level should a shallow Gregory end cap not qualify
  // either.
  const int valence = has_dart(topology) ? -1 : smooth_features_valence(topology);
  const bool exact_caps = valence >= 0 && valence <= kMaxExactValence;
  const bool shallow = exact_caps && options.smooth_level > kExactIsolation;
  const int level = shallow ? kExactIsolation : options.smooth_level;
  if (exact_caps && build_patches(m, level, true)) {
    if (shallow && valence > LimitSurfaceImpl::kShallowValence)
      m.deeper_isolation = std::min(options.smooth_level, kDeepIsolation);
    return surface;
  }
  if (!build_patches(m, level, false) && shallow) build_patches(m, options.smooth_level, false);
  return surface;
}

/// The patches, masks and ptex tables of m's topology with smooth extraordinary vertices isolated
/// to `smooth_level`, and the patches evaluated exactly; OpenSubdiv's end caps bilinear when
/// `exact_end_caps` (every one must then be exact), else Gregory. False when some bilinear end
/// cap, or Gregory one shallower than m.options.smooth_level, is not exact (only then is the
/// surface less accurate than the options ask).
bool build_patches(LimitSurfaceImpl& m, int smooth_level, bool exact_end_caps) {
  const CageTopology& topology = m.topology;
  const LimitSurfaceOptions& options = m.options;
  m.smooth_isolation = smooth_level;
  m.bilinear_end_caps = exact_end_caps;
  std::vector<int> crease_pairs, corner_ids;
  std::vector<float> crease_weights, corner_weights;
  std::unique_ptr<Far::TopologyRefiner> refiner =
      make_refiner(topology, crease_pairs, crease_weights, corner_ids, corner_weights);

  const int sharp = sharp_level(topology, options);
  Far::PatchTableFactory::Options popt(static_cast<unsigned>(sharp));
  popt.SetEndCapType(exact_end_caps ? Far::PatchTableFactory::Options::ENDCAP_BILINEAR_BASIS
                                    : Far::PatchTableFactory::Options::ENDCAP_GREGORY_BASIS);
  popt.useInfSharpPatch = true;
  popt.useSingleCreasePatch =
      false;  // creases are isolated instead: every patch is B-spline/Gregory
  popt.SetPatchPrecision<double>();
  // Only vertex data is evaluated: no varying patches or local points (their tables and stencils
  // are OpenSubdiv's defaults and a share of the serial build).
  popt.generateVaryingTables = false;
  popt.generateVaryingLocalPoints = false;
  Far::TopologyRefiner::AdaptiveOptions aopt = popt.GetRefineAdaptiveOptions();
  aopt.SetSecondaryLevel(has_dart(topology) ? sharp : smooth_level);
  refiner->RefineAdaptive(aopt);
  // The patch table and the subdivision masks only read the refiner: built side by side (the
  // factory is serial).
  tbb::parallel_invoke(
      [&] {
        m.patches.reset(Far::PatchTableFactory::Create(*refiner, popt));
        m.patch_map = std::make_unique<Far::PatchMap>(*m.patches);
      },
      [&] { m.levels = record_masks(*refiner); });
  m.cage_vertices = refiner->GetLevel(0).GetNumVertices();
  m.refined_vertices = refiner->GetNumVerticesTotal();
  const Far::StencilTableReal<double>* local = checked_local_points(*m.patches, m.refined_vertices);
  m.local_points = local ? local->GetNumStencils() : 0;

  const int nf = topology.face_count();
  m.face_offset.resize(nf);
  m.ptex_first.resize(nf);
  Far::PtexIndices ptex(*refiner);
  int offset = 0;
  for (int f = 0; f < nf; ++f) {
    m.face_offset[f] = offset;
    offset += topology.face_sizes[f];
    m.ptex_first[f] = ptex.GetFaceId(f);
  }
  m.ptex_to_face.resize(ptex.GetNumFaces());
  m.ptex_sub.resize(ptex.GetNumFaces());
  m.ptex_adjacent.resize(ptex.GetNumFaces());
  for (int f = 0; f < nf; ++f) {
    const int n = topology.face_sizes[f];
    const int subs = n == 4 ? 1 : n;
    for (int k = 0; k < subs; ++k) {
      const int p = m.ptex_first[f] + k;
      m.ptex_to_face[p] = f;
      m.ptex_sub[p] = n == 4 ? -1 : k;
      int adj_faces[4], adj_edges[4];
      ptex.GetAdjacency(*refiner, f, k, adj_faces, adj_edges);
      for (int e = 0; e < 4; ++e) m.ptex_adjacent[p][e] = adj_faces[e];
    }
  }
  // Holes (and, with boundary interpolation None, the faces on a boundary) have no patches: they
  // are no surface to bind to, and a search walking off a face meets them as a boundary.
  m.ptex_surface.resize(m.ptex_to_face.size());
  for (size_t p = 0; p < m.ptex_to_face.size(); ++p)
    m.ptex_surface[p] = m.patch_map->FindPatch(static_cast<int>(p), 0.5, 0.5) != nullptr;
  for (size_t p = 0; p < m.ptex_to_face.size(); ++p)
    for (int& q : m.ptex_adjacent[p])
      if (q >= 0 && !m.ptex_surface[static_cast<size_t>(q)]) q = -1;
  m.root_of_patch.clear();
  m.root_patches.clear();
  m.root_params.clear();
  m.rooted_handles.clear();
  if (!find_exact_patches(m, *refiner, options.smooth_level)) return false;
  if (exact_end_caps && smooth_level > kExactIsolation) find_root_patches(m, *refiner);
  return true;
}
}  // namespace

std::shared_ptr<const LimitSurface> LimitSurfaceImpl::deeper() const {
  if (deeper_isolation == 0) return nullptr;
  std::call_once(deeper_once, [&] {
    auto d = std::make_shared<LimitSurfaceImpl>();
    d->topology = topology;
    d->options = options;
    // Its end caps qualified at depth 2, so they do deeper (the same rings, farther from others).
    if (build_patches(*d, deeper_isolation, true)) deeper_surface = std::move(d);
  });
  return deeper_surface;
}

namespace {
/// Checks an index argument: ptf::Error(OutOfRange) unless 0 <= i < n.
void check_index(int i, size_t n, const char* what) {
  if (i < 0 || static_cast<size_t>(i) >= n)
    throw make_error(ErrorCode::OutOfRange, what, " ", i, " is outside [0, ", n, ")");
}
}  // namespace

const CageTopology& LimitSurface::topology() const {
  return surface_impl(*this).topology;
}
const LimitSurfaceOptions& LimitSurface::options() const {
  return surface_impl(*this).options;
}
int LimitSurface::ptex_face_count() const {
  return static_cast<int>(surface_impl(*this).ptex_to_face.size());
}
int LimitSurface::first_ptex_of_face(int f) const {
  const LimitSurfaceImpl& m = surface_impl(*this);
  check_index(f, m.ptex_first.size(), "face");
  return m.ptex_first[static_cast<size_t>(f)];
}
int LimitSurface::face_of_ptex(int p) const {
  const LimitSurfaceImpl& m = surface_impl(*this);
  check_index(p, m.ptex_to_face.size(), "ptex face");
  return m.ptex_to_face[static_cast<size_t>(p)];
}
int LimitSurface::control_point_count() const {
  const LimitSurfaceImpl& m = surface_impl(*this);
  return m.refined_vertices + m.local_points + m.stepped_points;
}
bool LimitSurface::has_surface(int p) const {
  const LimitSurfaceImpl& m = surface_impl(*this);
  check_index(p, m.ptex_surface.size(), "ptex face");
  return m.ptex_surface[static_cast<size_t>(p)] != 0;
}
int LimitSurface::ptex_neighbor(int p, int e) const {
  const LimitSurfaceImpl& m = surface_impl(*this);
  check_index(p, m.ptex_adjacent.size(), "ptex face");
  check_index(e, 4, "ptex edge");
  return m.ptex_adjacent[static_cast<size_t>(p)][static_cast<size_t>(e)];
}

namespace {
/// Every control point from the cage: refined level by level with the recorded masks (each pass
/// in parallel; every point is computed alone, so the result is the same for any thread count),
/// then the local points. Computed in double whatever Out is.
template <class Out>
void refine_points(const LimitSurfaceImpl& m, const float* cage_P, Out* out) {
  std::vector<double> x(3 * (static_cast<size_t>(m.refined_vertices)));
  for (size_t i = 0; i < 3 * static_cast<size_t>(m.cage_vertices); ++i) x[i] = cage_P[i];
  for (const LevelMasks& L : m.levels) {
    const int passes[3] = {0, L.from_parents, static_cast<int>(L.order.size())};
    for (int pass = 0; pass < 2; ++pass)
      tbb::parallel_for(tbb::blocked_range<int>(passes[pass], passes[pass + 1], 2048),
                        [&](const tbb::blocked_range<int>& r) {
                          for (int k = r.begin(); k < r.end(); ++k) {
                            const size_t c = static_cast<size_t>(L.order[static_cast<size_t>(k)]);
                            double acc[3] = {0, 0, 0};
                            for (int e = L.begin[c]; e < L.end[c]; ++e) {
                              const double* src =
                                  &x[3 * static_cast<size_t>(L.source[static_cast<size_t>(e)])];
                              const double w = L.weight[static_cast<size_t>(e)];
                              acc[0] += w * src[0];
                              acc[1] += w * src[1];
                              acc[2] += w * src[2];
                            }
                            double* dst = &x[3 * (static_cast<size_t>(L.first) + c)];
                            dst[0] = acc[0], dst[1] = acc[1], dst[2] = acc[2];
                          }
                        });
  }
  for (size_t i = 0; i < x.size(); ++i) out[i] = static_cast<Out>(x[i]);
  if (m.local_points > 0) {
    const Far::StencilTableReal<double>* local = m.patches->GetLocalPointStencilTable<double>();
    const int* sizes = local->GetSizes().data();
    const Far::Index* offsets = local->GetOffsets().data();
    const Far::Index* indices = local->GetControlIndices().data();
    const double* weights = local->GetWeights().data();
    tbb::parallel_for(
        tbb::blocked_range<int>(0, m.local_points, 1024), [&](const tbb::blocked_range<int>& r) {
          for (int i = r.begin(); i < r.end(); ++i) {
            double acc[3] = {0, 0, 0};
            for (int k = 0; k < sizes[i]; ++k) {
              const double* src = &x[3 * static_cast<size_t>(indices[offsets[i] + k])];
              const double w = weights[offsets[i] + k];
              acc[0] += w * src[0];
              acc[1] += w * src[1];
              acc[2] += w * src[2];
            }
            Out* dst = out + 3 * (static_cast<size_t>(m.refined_vertices) + static_cast<size_t>(i));
            dst[0] = static_cast<Out>(acc[0]);
            dst[1] = static_cast<Out>(acc[1]);
            dst[2] = static_cast<Out>(acc[2]);
          }
        });
  }
  // The exact patches' rings after their first steps, level by level in double (the first from
  // the refined vertices, each next one from the previous one's ring).
  tbb::parallel_for(
      tbb::blocked_range<size_t>(0, m.exact_patches.size(), 64),
      [&](const tbb::blocked_range<size_t>& r) {
        std::vector<double> ring_points, level;
        for (size_t e = r.begin(); e < r.end(); ++e) {
          const LimitSurfaceImpl::ExactPatch& xp = m.exact_patches[e];
          const RingSubdivision& S = m.ring_steps[static_cast<size_t>(xp.step)];
          const size_t D = 2 * static_cast<size_t>(xp.valence) + 8, rows = D + 9;
          const int* ring = &m.exact_points[static_cast<size_t>(xp.ring)];
          ring_points.resize(3 * D);
          for (size_t i = 0; i < D; ++i)
            for (size_t c = 0; c < 3; ++c)
              ring_points[3 * i + c] = x[3 * static_cast<size_t>(ring[i]) + c];
          level.resize(3 * rows);
          for (int l = 0; l < xp.levels; ++l) {
            for (size_t row = 0; row < rows; ++row)
              S.apply_row(static_cast<int>(row), ring_points.data(), &level[3 * row]);
            Out* dst = out + 3 * (static_cast<size_t>(xp.stepped) + static_cast<size_t>(l) * rows);
            for (size_t i = 0; i < 3 * rows; ++i) dst[i] = static_cast<Out>(level[i]);
            std::copy(level.begin(), level.begin() + static_cast<ptrdiff_t>(3 * D),
                      ring_points.begin());
          }
        }
      });
}
}  // namespace

void LimitSurface::compute_control_points(const float* cage_P, double* out) const {
  refine_points(surface_impl(*this), cage_P, out);
}
void LimitSurface::compute_control_points(const float* cage_P, float* out) const {
  refine_points(surface_impl(*this), cage_P, out);
}

const Far::PatchTable::PatchHandle& LimitSurfaceImpl::find_patch(int p, double u, double v) const {
  const Far::PatchTable::PatchHandle* h = patch_map->FindPatch(p, u, v);
  if (!h) throw make_error(ErrorCode::DegenerateGeometry, "no limit patch for ptex face ", p);
  return *h;
}

namespace {

/// A regular (bicubic B-spline) patch evaluated in tensor-product form: the generic basis of
/// PatchTable::EvaluateBasis costs several times more and dominates binding.
template <bool second>
void evaluate_regular(const Far::PatchParam& param, Far::ConstIndexArray cvs, const double* cp,
                      double u, double v, SurfaceSample& out) {
  const double scale = 1.0 / param.GetParamFraction();  // patch parameter per ptex parameter
  const double s = std::clamp(u * scale - param.GetU(), 0.0, 1.0);
  const double t = std::clamp(v * scale - param.GetV(), 0.0, 1.0);
  const int boundary = param.GetBoundary();
  double Bs[4], Ds[4], DDs[4], Bt[4], Dt[4], DDt[4];
  rules::bspline_basis(s, bool(boundary & 8), bool(boundary & 2), Bs, Ds, DDs);
  rules::bspline_basis(t, bool(boundary & 1), bool(boundary & 4), Bt, Dt, DDt);
  double P[3] = {0, 0, 0}, Du[3] = {0, 0, 0}, Dv[3] = {0, 0, 0};
  double Duu[3] = {0, 0, 0}, Duv[3] = {0, 0, 0}, Dvv[3] = {0, 0, 0};
  for (int i = 0; i < 4; ++i) {  // rows along v, columns along u
    double row[3] = {0, 0, 0}, row_u[3] = {0, 0, 0}, row_uu[3] = {0, 0, 0};
    for (int j = 0; j < 4; ++j) {
      const double* x = cp + 3 * static_cast<size_t>(cvs[4 * i + j]);
      for (int c = 0; c < 3; ++c) {
        row[c] += Bs[j] * x[c];
        row_u[c] += Ds[j] * x[c];
        if (second) row_uu[c] += DDs[j] * x[c];
      }
    }
    for (int c = 0; c < 3; ++c) {
      P[c] += Bt[i] * row[c];
      Du[c] += Bt[i] * row_u[c];
      Dv[c] += Dt[i] * row[c];
      if (second) {
        Duu[c] += Bt[i] * row_uu[c];
        Duv[c] += Dt[i] * row_u[c];
        Dvv[c] += DDt[i] * row[c];
      }
    }
  }
  for (int c = 0; c < 3; ++c) {
    out.P[c] = P[c];
    out.Du[c] = Du[c] * scale;
    out.Dv[c] = Dv[c] * scale;
    if (second) {
      out.Duu[c] = Duu[c] * scale * scale;
      out.Duv[c] = Duv[c] * scale * scale;
      out.Dvv[c] = Dvv[c] * scale * scale;
    }
  }
}

}  // namespace

bool LimitSurfaceImpl::regular_grid(const double* cp, int p, int n, double* out) const {
  const Far::PatchTable::PatchHandle& h = find_patch(p, 0.5, 0.5);
  if (patches->GetPatchArrayDescriptor(h.arrayIndex).GetType() != Far::PatchDescriptor::REGULAR ||
      exact_of_patch[static_cast<size_t>(h.patchIndex)] >= 0)
    return false;
  const Far::PatchParam param = patches->GetPatchParam(h);
  if (param.GetParamFraction() != 1.0 || param.GetU() != 0 || param.GetV() != 0) return false;
  const Far::ConstIndexArray cvs = patches->GetPatchVertices(h);
  const int boundary = param.GetBoundary();
  // Per grid column the patch rows' sums along u, then per point their sum along v: the
  // arithmetic of evaluate_regular, each row sum computed once per column instead of per point.
  std::vector<double> rows(static_cast<size_t>(n) * 12);
  std::vector<double> Bt(static_cast<size_t>(n) * 4);
  for (int k = 0; k < n; ++k) {
    const double s = std::clamp(double(k) / (n - 1), 0.0, 1.0);
    double B[4], D[4], DD[4];
    rules::bspline_basis(s, bool(boundary & 8), bool(boundary & 2), B, D, DD);
    for (int i = 0; i < 4; ++i) {
      double row[3] = {0, 0, 0};
      for (int j = 0; j < 4; ++j) {
        const double* x = cp + 3 * static_cast<size_t>(cvs[4 * i + j]);
        for (int c = 0; c < 3; ++c) row[c] += B[j] * x[c];
      }
      double* r = &rows[12 * static_cast<size_t>(k) + 3 * static_cast<size_t>(i)];
      for (int c = 0; c < 3; ++c) r[c] = row[c];
    }
    rules::bspline_basis(s, bool(boundary & 1), bool(boundary & 4), B, D, DD);
    for (int i = 0; i < 4; ++i) Bt[4 * static_cast<size_t>(k) + i] = B[i];
  }
  for (int jv = 0; jv < n; ++jv)
    for (int iu = 0; iu < n; ++iu) {
      double P[3] = {0, 0, 0};
      const double* bt = &Bt[4 * static_cast<size_t>(jv)];
      const double* r = &rows[12 * static_cast<size_t>(iu)];
      for (int i = 0; i < 4; ++i)
        for (int c = 0; c < 3; ++c) P[c] += bt[i] * r[3 * i + c];
      for (int c = 0; c < 3; ++c) out[3 * (static_cast<size_t>(jv) * n + iu) + c] = P[c];
    }
  return true;
}

namespace {
/// The parameters of an exact patch's corner quad (exact_patch.h: s toward the next corner in
/// winding order, t toward the previous one) at ptex location (u, v).
void corner_params(int corner, const Far::PatchParam& param, double u, double v, double& s,
                   double& t) {
  param.Normalize(u, v);
  u = std::clamp(u, 0.0, 1.0), v = std::clamp(v, 0.0, 1.0);
  s = corner == 0 ? u : corner == 1 ? v : corner == 2 ? 1 - u : 1 - v;
  t = corner == 0 ? v : corner == 1 ? 1 - u : corner == 2 ? 1 - v : u;
}
/// Derivatives in ptex parameters (value, then d/du, d/dv, d2/du2, d2/dudv, d2/dv2) from the
/// corner quad's (value, d/ds, d/dt, d2/ds2, d2/dsdt, d2/dt2), k ptex parameter per patch one.
void patch_derivatives(int corner, double k, const double d[6], bool second, double out[6]) {
  out[0] = d[0];
  switch (corner) {
    case 0:
      out[1] = d[1], out[2] = d[2];
      break;
    case 1:
      out[1] = -d[2], out[2] = d[1];
      break;
    case 2:
      out[1] = -d[1], out[2] = -d[2];
      break;
    default:
      out[1] = d[2], out[2] = -d[1];
      break;
  }
  out[1] *= k, out[2] *= k;
  if (!second) return;
  // s and t swap roles on corners 1 and 3 (the mixed derivative changes sign there).
  const bool swapped = corner == 1 || corner == 3;
  out[3] = (swapped ? d[5] : d[3]) * k * k;
  out[5] = (swapped ? d[3] : d[5]) * k * k;
  out[4] = (swapped ? -d[4] : d[4]) * k * k;
}
}  // namespace

void LimitSurface::evaluate(const double* cp, const SurfaceLocation& at, SurfaceSample& out,
                            bool second) const {
  const LimitSurfaceImpl& m = surface_impl(*this);
  const double u = std::clamp(at.u, 0.0, 1.0), v = std::clamp(at.v, 0.0, 1.0);
  const Far::PatchTable::PatchHandle& h = m.find_patch(at.ptex_face, u, v);
  if (m.patches->GetPatchArrayDescriptor(h.arrayIndex).GetType() == Far::PatchDescriptor::REGULAR &&
      m.exact_of_patch[static_cast<size_t>(h.patchIndex)] < 0) {
    if (second)
      evaluate_regular<true>(m.patches->GetPatchParam(h), m.patches->GetPatchVertices(h), cp, u, v,
                             out);
    else
      evaluate_regular<false>(m.patches->GetPatchParam(h), m.patches->GetPatchVertices(h), cp, u, v,
                              out);
    return;
  }
  const int x = m.exact_of_patch[static_cast<size_t>(h.patchIndex)];
  if (x >= 0) {
    // Exact near a smooth extraordinary vertex: its stepped levels or its ring (exact_patch.h).
    const LimitSurfaceImpl::ExactPatch& e = m.exact_patches[static_cast<size_t>(x)];
    const Far::PatchParam param = m.patches->GetPatchParam(h);
    double s, t, q[6][3];
    corner_params(e.corner, param, u, v, s, t);
    const RingSubdivision& S = m.ring_steps[static_cast<size_t>(e.step)];
    if (e.levels > 0) {
      exact_corner_evaluate_stepped(S, s, t, cp + 3 * static_cast<size_t>(e.stepped), e.levels, q,
                                    second);
    } else {
      double R[3 * kMaxExactPoints];
      const int* ring = &m.exact_points[static_cast<size_t>(e.ring)];
      for (int i = 0; i < 2 * e.valence + 8; ++i)
        for (int c = 0; c < 3; ++c)
          R[3 * i + c] = cp[3 * static_cast<size_t>(ring[i]) + static_cast<size_t>(c)];
      exact_corner_evaluate(S, s, t, R, q, second);
    }
    const double k = 1.0 / param.GetParamFraction();
    for (int c = 0; c < 3; ++c) {
      const double d[6] = {q[0][c],
                           q[1][c],
                           q[2][c],
                           second ? q[3][c] : 0.0,
                           second ? q[4][c] : 0.0,
                           second ? q[5][c] : 0.0};
      double p[6];
      patch_derivatives(e.corner, k, d, second, p);
      out.P[c] = p[0], out.Du[c] = p[1], out.Dv[c] = p[2];
      if (second) out.Duu[c] = p[3], out.Duv[c] = p[4], out.Dvv[c] = p[5];
    }
    return;
  }
  double wP[20], wDu[20], wDv[20], wDuu[20], wDuv[20], wDvv[20];
  const int n = m.basis(h, u, v, wP, wDu, wDv, second ? wDuu : nullptr, second ? wDuv : nullptr,
                        second ? wDvv : nullptr);
  const LimitSurfaceImpl::PatchPoints points = m.patch_points(h);
  for (int c = 0; c < 3; ++c) {
    double P = 0, Du = 0, Dv = 0, Duu = 0, Duv = 0, Dvv = 0;
    for (int i = 0; i < n; ++i) {
      const double x = cp[3 * static_cast<size_t>(points.index[i]) + static_cast<size_t>(c)];
      P += wP[i] * x;
      Du += wDu[i] * x;
      Dv += wDv[i] * x;
      if (second) {
        Duu += wDuu[i] * x;
        Duv += wDuv[i] * x;
        Dvv += wDvv[i] * x;
      }
    }
    out.P[c] = P;
    out.Du[c] = Du;
    out.Dv[c] = Dv;
    if (second) {
      out.Duu[c] = Duu;
      out.Duv[c] = Duv;
      out.Dvv[c] = Dvv;
    }
  }
}

const LimitSurfaceImpl::ExactPatch* LimitSurfaceImpl::exact_of(
    const Far::PatchTable::PatchHandle& h) const {
  if (is_rooted(h)) return &root_patches[static_cast<size_t>(root_index(h))];
  const int x = exact_of_patch[static_cast<size_t>(h.patchIndex)];
  return x >= 0 ? &exact_patches[static_cast<size_t>(x)] : nullptr;
}

LimitSurfaceImpl::PatchPoints LimitSurfaceImpl::patch_points(
    const Far::PatchTable::PatchHandle& h) const {
  if (const ExactPatch* e = exact_of(h))
    return {&exact_points[static_cast<size_t>(e->ring)], 2 * e->valence + 8};
  const Far::ConstIndexArray cvs = patches->GetPatchVertices(h);
  return {&cvs[0], cvs.size()};
}

int LimitSurfaceImpl::basis(const Far::PatchTable::PatchHandle& h, double u, double v, double* wP,
                            double* wDu, double* wDv, double* wDuu, double* wDuv,
                            double* wDvv) const {
  const bool second = wDuu != nullptr && wDuv != nullptr && wDvv != nullptr;
  const ExactPatch* exact = exact_of(h);
  if (!exact) {
    const Far::PatchParam param = patches->GetPatchParam(h);
    patches->EvaluateBasis(h, u, v, wP, wDu, wDv, second ? wDuu : nullptr, second ? wDuv : nullptr,
                           second ? wDvv : nullptr);
    const int n = patches->GetPatchArrayDescriptor(h.arrayIndex).GetNumControlVertices();
    const double c = derivative_correction(param);
    if (c != 1.0)
      for (int i = 0; i < n; ++i) {
        wDu[i] *= c, wDv[i] *= c;
        if (second) wDuu[i] *= c * c, wDuv[i] *= c * c, wDvv[i] *= c * c;
      }
    return n;
  }
  const ExactPatch& e = *exact;
  // A rooted handle is evaluated over its depth-2 ancestor's range.
  const Far::PatchParam param =
      is_rooted(h) ? root_params[static_cast<size_t>(root_index(h))] : patches->GetPatchParam(h);
  const int n = 2 * e.valence + 8;
  double s, t;
  corner_params(e.corner, param, u, v, s, t);
  double w[6][kMaxExactPoints];
  exact_corner_basis(ring_steps[static_cast<size_t>(e.step)], s, t, w[0], w[1], w[2],
                     second ? w[3] : nullptr, second ? w[4] : nullptr, second ? w[5] : nullptr);
  const double k = 1.0 / param.GetParamFraction();
  for (int i = 0; i < n; ++i) {
    wP[i] = w[0][i];
    const double d[6] = {w[0][i], w[1][i], w[2][i], w[3][i], w[4][i], w[5][i]};
    double p[6];
    patch_derivatives(e.corner, k, d, second, p);
    wDu[i] = p[1], wDv[i] = p[2];
    if (second) wDuu[i] = p[3], wDuv[i] = p[4], wDvv[i] = p[5];
  }
  return n;
}

void LimitSurface::cage_quad_corners(const float* P, int p, double q[4][3]) const {
  const LimitSurfaceImpl& m = surface_impl(*this);
  check_index(p, m.ptex_to_face.size(), "ptex face");
  const int f = m.ptex_to_face[p];
  const int n = m.topology.face_sizes[f];
  const int* fv = m.topology.face_vertices.data() + m.face_offset[f];
  auto load = [&](int vi, double out[3]) {
    for (int c = 0; c < 3; ++c) out[c] = P[3 * vi + c];
  };
  if (n == 4) {
    for (int k = 0; k < 4; ++k) load(fv[k], q[k]);
    return;
  }
  const int k = m.ptex_sub[p];
  double a[3], b[3], prev[3], centre[3] = {0, 0, 0};
  // Neighbours in the face without an integer division (this runs for every n-gon sub-quad of
  // every pose a frame reads the cage in).
  load(fv[k], a);
  load(fv[k + 1 < n ? k + 1 : 0], b);
  load(fv[k > 0 ? k - 1 : n - 1], prev);
  for (int i = 0; i < n; ++i)
    for (int c = 0; c < 3; ++c) centre[c] += P[3 * fv[i] + c];
  for (int c = 0; c < 3; ++c) {
    q[0][c] = a[c];
    q[1][c] = 0.5 * (a[c] + b[c]);
    q[2][c] = centre[c] / n;
    q[3][c] = 0.5 * (a[c] + prev[c]);
  }
}

void LimitSurface::evaluate_cage(const float* cage_P, const SurfaceLocation& at,
                                 SurfaceSample& out) const {
  double q[4][3];
  cage_quad_corners(cage_P, at.ptex_face, q);
  const double u = std::clamp(at.u, 0.0, 1.0), v = std::clamp(at.v, 0.0, 1.0);
  rules::bilinear(q[0], q[1], q[2], q[3], u, v, out.P, out.Du, out.Dv);
}

}  // namespace ptf
