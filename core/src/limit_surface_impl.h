// Internals of ptf::LimitSurface shared by the bind and deform code (not installed).
#pragma once

#include <opensubdiv/far/patchMap.h>
#include <opensubdiv/far/patchTable.h>
#include <opensubdiv/far/stencilTable.h>
#include <opensubdiv/far/topologyRefiner.h>

#include <array>
#include <memory>
#include <vector>

#include "ptframes/limit_surface.h"

namespace ptf {

namespace Far = OpenSubdiv::Far;

struct LimitSurface::Impl {
  CageTopology topology;
  LimitSurfaceOptions options;

  std::unique_ptr<Far::TopologyRefiner> refiner;
  std::unique_ptr<Far::PatchTable> patches;
  std::unique_ptr<Far::PatchMap> patch_map;
  /// Base cage vertices -> every control point the patches index (refined levels + local points).
  std::unique_ptr<const Far::StencilTableReal<double>> control_stencils;

  std::vector<int> face_offset;   ///< #F offset of each face in topology.face_vertices
  std::vector<int> ptex_first;    ///< #F first ptex id of each face
  std::vector<int> ptex_to_face;  ///< #ptex cage face
  std::vector<int> ptex_sub;      ///< #ptex sub-quad index within an n-gon, -1 for a quad face
  std::vector<std::array<int, 4>> ptex_adjacent;  ///< #ptex neighbour across edges 0..3, -1: none

  /// Patch containing (u,v) of ptex face p; never null for a validated cage.
  const Far::PatchTable::PatchHandle& find_patch(int p, double u, double v) const;

  /// Scale that corrects OpenSubdiv 3.5's derivative weights: EvaluateBasis scales by 2^depth, but
  /// the sub-quads of an n-gon start at depth 1 (their parameter spans 2^(depth-1) patches).
  static double derivative_correction(const Far::PatchParam& param) {
    return param.NonQuadRoot() ? 0.5 : 1.0;
  }
};

}  // namespace ptf
