#include "bfr_reference.h"

#include <opensubdiv/far/primvarRefiner.h>
#include <opensubdiv/far/topologyDescriptor.h>

#include <algorithm>
#include <cmath>
#include <stdexcept>

namespace ptf::test {

namespace Far = OpenSubdiv::Far;
namespace Bfr = OpenSubdiv::Bfr;
namespace Sdc = OpenSubdiv::Sdc;

std::unique_ptr<Far::TopologyRefiner> reference_refiner(const CageTopology& t) {
  Sdc::Options sdc;
  switch (t.boundary) {
    case BoundaryInterpolation::EdgeOnly:
      sdc.SetVtxBoundaryInterpolation(Sdc::Options::VTX_BOUNDARY_EDGE_ONLY);
      break;
    case BoundaryInterpolation::EdgeAndCorner:
      sdc.SetVtxBoundaryInterpolation(Sdc::Options::VTX_BOUNDARY_EDGE_AND_CORNER);
      break;
    case BoundaryInterpolation::None:
      sdc.SetVtxBoundaryInterpolation(Sdc::Options::VTX_BOUNDARY_NONE);
      break;
  }
  sdc.SetCreasingMethod(t.crease_method == CreaseMethod::Chaikin ? Sdc::Options::CREASE_CHAIKIN
                                                                 : Sdc::Options::CREASE_UNIFORM);
  sdc.SetTriangleSubdivision(t.triangles == TriangleSubdivision::Smooth
                                 ? Sdc::Options::TRI_SUB_SMOOTH
                                 : Sdc::Options::TRI_SUB_CATMARK);
  sdc.SetFVarLinearInterpolation(Sdc::Options::FVAR_LINEAR_ALL);
  Far::TopologyDescriptor d;
  d.numVertices = t.vertex_count;
  d.numFaces = t.face_count();
  d.numVertsPerFace = t.face_sizes.data();
  d.vertIndicesPerFace = t.face_vertices.data();
  std::vector<int> pairs, corners;
  std::vector<float> pair_w, corner_w;
  for (const auto& e : t.edge_sharpness) {
    pairs.push_back(e.v0);
    pairs.push_back(e.v1);
    pair_w.push_back(e.sharpness);
  }
  for (const auto& v : t.vertex_sharpness) {
    corners.push_back(v.vertex);
    corner_w.push_back(v.sharpness);
  }
  for (const int v : pinched_vertices(t)) {  // the surface's rule for them (cage.h)
    corners.push_back(v);
    corner_w.push_back(10.0f);
  }
  d.numCreases = static_cast<int>(pair_w.size());
  d.creaseVertexIndexPairs = pairs.data();
  d.creaseWeights = pair_w.data();
  d.numCorners = static_cast<int>(corner_w.size());
  d.cornerVertexIndices = corners.data();
  d.cornerWeights = corner_w.data();
  d.numHoles = static_cast<int>(t.holes.size());
  d.holeIndices = t.holes.data();
  using F = Far::TopologyRefinerFactory<Far::TopologyDescriptor>;  // copies what it reads
  return std::unique_ptr<Far::TopologyRefiner>(F::Create(d, F::Options(Sdc::SCHEME_CATMARK, sdc)));
}

BfrReference::BfrReference(const Cage& c, int smooth, int sharp)
    : cage_(c), refiner_(reference_refiner(c.topology)) {
  if (!refiner_) throw std::runtime_error("OpenSubdiv refuses the reference topology");
  Bfr::SurfaceFactory::Options o;
  o.SetApproxLevelSmooth(smooth).SetApproxLevelSharp(sharp);
  factory_ = std::make_unique<Bfr::RefinerSurfaceFactory<>>(*refiner_, o);
  for (double x : c.positions) P_.push_back(x);
}

BfrReference::~BfrReference() = default;

bool BfrReference::has_surface(int f) const {
  return factory_->FaceHasLimitSurface(f);
}

void BfrReference::evaluate(int f, int sub, double u, double v, double out[3]) const {
  if (f != face_) {
    surface_ = std::make_unique<Bfr::Surface<double>>();
    if (!factory_->InitVertexSurface(f, surface_.get()) || !surface_->IsValid())
      throw std::runtime_error("Bfr has no surface for face " + std::to_string(f));
    patch_points_.resize(3 * static_cast<size_t>(surface_->GetNumPatchPoints()));
    surface_->PreparePatchPoints(P_.data(), 3, patch_points_.data(), 3);
    face_ = f;
  }
  double uv[2] = {u, v};
  if (cage_.topology.face_sizes[static_cast<size_t>(f)] != 4) {
    // Bfr's (unnormalized) sub-face tile spans [0, 0.5]^2 per sub-face: half the ptex range.
    const double sub_uv[2] = {0.5 * u, 0.5 * v};
    surface_->GetParameterization().ConvertSubFaceToCoord(sub, sub_uv, uv);
  }
  surface_->Evaluate(uv, patch_points_.data(), 3, out);
}

namespace {
/// Far's primvar type for positions.
struct Point3 {
  double p[3];
  void Clear() { p[0] = p[1] = p[2] = 0; }
  void AddWithWeight(const Point3& o, double w) {
    for (int c = 0; c < 3; ++c) p[c] += w * o.p[c];
  }
};
}  // namespace

ExactLimitPoints::ExactLimitPoints(const Cage& c, int min_level)
    : refiner_(reference_refiner(c.topology)) {
  if (!refiner_) throw std::runtime_error("OpenSubdiv refuses the reference topology");
  double s = 0;
  for (const auto& e : c.topology.edge_sharpness)
    if (e.sharpness < 10) s = std::max(s, double(e.sharpness));
  for (const auto& v : c.topology.vertex_sharpness)
    if (v.sharpness < 10) s = std::max(s, double(v.sharpness));
  level_ = std::max(min_level, static_cast<int>(std::ceil(s)) + 1);
  Far::TopologyRefiner::UniformOptions uniform(level_);
  uniform.fullTopologyInLastLevel = true;  // the limit masks need the last level's neighbourhoods
  refiner_->RefineUniform(uniform);
  std::vector<Point3> src(static_cast<size_t>(c.topology.vertex_count));
  for (size_t v = 0; v < src.size(); ++v)
    for (int k = 0; k < 3; ++k) src[v].p[k] = c.positions[3 * v + k];
  Far::PrimvarRefinerReal<double> primvar(*refiner_);
  std::vector<Point3> cur = src, next;
  for (int l = 1; l <= level_; ++l) {
    next.resize(static_cast<size_t>(refiner_->GetLevel(l).GetNumVertices()));
    primvar.Interpolate(l, cur, next);
    cur.swap(next);
  }
  std::vector<Point3> lim(cur.size());
  primvar.Limit(cur, lim);
  for (const Point3& q : lim) limit_.insert(limit_.end(), q.p, q.p + 3);
  // Descendants: a vertex's child vertex level by level; an edge's or a face's child vertex at
  // level 1, then its child vertex.
  const Far::TopologyLevel& base = refiner_->GetLevel(0);
  auto descend = [&](int v, int from) {
    for (int l = from; l < level_; ++l) v = refiner_->GetLevel(l).GetVertexChildVertex(v);
    return v;
  };
  for (int v = 0; v < base.GetNumVertices(); ++v) vertex_.push_back(descend(v, 0));
  for (int f = 0; f < base.GetNumFaces(); ++f)
    face_.push_back(descend(base.GetFaceChildVertex(f), 1));
  for (int e = 0; e < base.GetNumEdges(); ++e)
    edge_.push_back(descend(base.GetEdgeChildVertex(e), 1));
}

const double* ExactLimitPoints::edge_midpoint(int a, int b) const {
  const int e = refiner_->GetLevel(0).FindEdge(a, b);
  if (e < 0) throw std::runtime_error("no edge " + std::to_string(a) + "-" + std::to_string(b));
  return &limit_[3 * static_cast<size_t>(edge_[static_cast<size_t>(e)])];
}

}  // namespace ptf::test
