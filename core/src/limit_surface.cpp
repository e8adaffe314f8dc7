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
    // reserving skips most regrowth of the level's largest arrays.
    masks.source.reserve(6 * static_cast<size_t>(children));
    masks.weight.reserve(6 * static_cast<size_t>(children));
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
    masks.source.shrink_to_fit();
    masks.weight.shrink_to_fit();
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
  constexpr float kInfinitelySharp = 10.0f;  // Sdc::Crease::SHARPNESS_INFINITE
  std::vector<int> sharp_edges(static_cast<size_t>(t.vertex_count), 0);
  for (const EdgeSharpness& e : t.edge_sharpness)
    if (e.sharpness >= kInfinitelySharp) {
      ++sharp_edges[static_cast<size_t>(e.v0)];
      ++sharp_edges[static_cast<size_t>(e.v1)];
    }
  for (const VertexSharpness& c : t.vertex_sharpness)
    if (c.sharpness >= kInfinitelySharp) sharp_edges[static_cast<size_t>(c.vertex)] = 0;
  return std::find(sharp_edges.begin(), sharp_edges.end(), 1) != sharp_edges.end();
}

/// The isolation depth of sharp features: the option, or ceil of the largest finite sharpness
/// when that is deeper (a semi-sharp feature is exact at that depth), at most 10; 10 with a dart.
int sharp_level(const CageTopology& t, const LimitSurfaceOptions& options) {
  float s = 0;
  for (const EdgeSharpness& e : t.edge_sharpness)
    if (e.sharpness < 10.0f) s = std::max(s, e.sharpness);
  for (const VertexSharpness& c : t.vertex_sharpness)
    if (c.sharpness < 10.0f) s = std::max(s, c.sharpness);
  if (has_dart(t)) return 10;
  return std::max(options.isolation_level, std::min(10, static_cast<int>(std::ceil(s))));
}

/// Builds the surface of a validated topology.
std::shared_ptr<const LimitSurface> build(const CageTopology& topology,
                                          const LimitSurfaceOptions& options) {
  options.validate();
  auto surface = std::make_shared<LimitSurfaceImpl>();
  LimitSurfaceImpl& m = *surface;
  m.topology = topology;
  m.options = options;

  std::vector<int> crease_pairs, corner_ids;
  std::vector<float> crease_weights, corner_weights;
  std::unique_ptr<Far::TopologyRefiner> refiner =
      make_refiner(topology, crease_pairs, crease_weights, corner_ids, corner_weights);

  const int sharp = sharp_level(topology, options);
  Far::PatchTableFactory::Options popt(static_cast<unsigned>(sharp));
  popt.SetEndCapType(Far::PatchTableFactory::Options::ENDCAP_GREGORY_BASIS);
  popt.useInfSharpPatch = true;
  popt.useSingleCreasePatch =
      false;  // creases are isolated instead: every patch is B-spline/Gregory
  popt.SetPatchPrecision<double>();
  // Only vertex data is evaluated: no varying patches or local points (their tables and stencils
  // are OpenSubdiv's defaults and a share of the serial build).
  popt.generateVaryingTables = false;
  popt.generateVaryingLocalPoints = false;
  Far::TopologyRefiner::AdaptiveOptions aopt = popt.GetRefineAdaptiveOptions();
  aopt.SetSecondaryLevel(has_dart(topology) ? sharp : options.smooth_level);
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
  return surface;
}
}  // namespace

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
  return m.refined_vertices + m.local_points;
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
  if (patches->GetPatchArrayDescriptor(h.arrayIndex).GetType() != Far::PatchDescriptor::REGULAR)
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

void LimitSurface::evaluate(const double* cp, const SurfaceLocation& at, SurfaceSample& out,
                            bool second) const {
  const LimitSurfaceImpl& m = surface_impl(*this);
  const double u = std::clamp(at.u, 0.0, 1.0), v = std::clamp(at.v, 0.0, 1.0);
  const Far::PatchTable::PatchHandle& h = m.find_patch(at.ptex_face, u, v);
  if (m.patches->GetPatchArrayDescriptor(h.arrayIndex).GetType() == Far::PatchDescriptor::REGULAR) {
    if (second)
      evaluate_regular<true>(m.patches->GetPatchParam(h), m.patches->GetPatchVertices(h), cp, u, v,
                             out);
    else
      evaluate_regular<false>(m.patches->GetPatchParam(h), m.patches->GetPatchVertices(h), cp, u, v,
                              out);
    return;
  }
  double wP[20], wDu[20], wDv[20], wDuu[20], wDuv[20], wDvv[20];
  m.patches->EvaluateBasis(h, u, v, wP, wDu, wDv, second ? wDuu : nullptr, second ? wDuv : nullptr,
                           second ? wDvv : nullptr);
  const Far::ConstIndexArray cvs = m.patches->GetPatchVertices(h);
  const double s1 = LimitSurfaceImpl::derivative_correction(m.patches->GetPatchParam(h));
  for (int c = 0; c < 3; ++c) {
    double P = 0, Du = 0, Dv = 0, Duu = 0, Duv = 0, Dvv = 0;
    for (int i = 0; i < cvs.size(); ++i) {
      const double x = cp[3 * cvs[i] + c];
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
    out.Du[c] = Du * s1;
    out.Dv[c] = Dv * s1;
    if (second) {
      out.Duu[c] = Duu * s1 * s1;
      out.Duv[c] = Duv * s1 * s1;
      out.Dvv[c] = Dvv * s1 * s1;
    }
  }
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
  load(fv[k], a);
  load(fv[(k + 1) % n], b);
  load(fv[(k + n - 1) % n], prev);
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
