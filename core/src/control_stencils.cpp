// Stencils of control points over the cage's vertices (limit_surface_impl.h, ControlStencils):
// factorized from the subdivision masks LimitSurface recorded at its build, level by level, for
// the points a deformer reads (or every point once, shared by the deformers of dense skins).
#include <opensubdiv/far/stencilTable.h>
#include <tbb/blocked_range.h>
#include <tbb/enumerable_thread_specific.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <cstdint>
#include <vector>

#include "limit_surface_impl.h"
#include "make_error.h"
#include "ptframes/error.h"

namespace ptf {
namespace {

/// Dense accumulator over cage vertices: a stamp per vertex tells whether it is in the stencil
/// being built, so nothing is cleared between stencils.
struct StencilScratch {
  std::vector<double> acc;
  std::vector<std::uint32_t> stamp;
  std::vector<int> touched;
  std::uint32_t current = 0;
  ControlStencils::Block block;  ///< a chunk's stencils, copied out at their exact size (fresh
                                 ///< pages cost more than the copy; growing blocks touched twice)
};

/// Stencils of `points` (control point indices) from their recorded masks, in parallel over fixed
/// chunks that each become a block: the table is the same for any thread count. A mask entry must
/// name a control point whose stencil is already final.
template <class MaskOf>
void factorize_points(const std::vector<int>& points, int cage_vertices, const MaskOf& mask_of,
                      tbb::enumerable_thread_specific<StencilScratch>& scratch,
                      ControlStencils& out) {
  constexpr int kChunk = 4096;
  const int n = static_cast<int>(points.size());
  const int chunks = (n + kChunk - 1) / kChunk;
  const int first_block = static_cast<int>(out.blocks.size());
  out.blocks.resize(out.blocks.size() + static_cast<size_t>(chunks));
  tbb::parallel_for(
      tbb::blocked_range<int>(0, chunks, 1),
      [&](const tbb::blocked_range<int>& r) {
        StencilScratch& s = scratch.local();
        if (s.acc.empty()) {
          s.acc.assign(static_cast<size_t>(cage_vertices), 0.0);
          s.stamp.assign(static_cast<size_t>(cage_vertices), 0);
        }
        for (int c = r.begin(); c < r.end(); ++c) {
          const int block = first_block + c;
          ControlStencils::Block& res = s.block;
          res.vertex.clear();
          res.weight.clear();
          const int last = std::min(n, (c + 1) * kChunk);
          for (int k = c * kChunk; k < last; ++k) {
            if (++s.current == 0) {  // stamps wrapped around: forget them all
              std::fill(s.stamp.begin(), s.stamp.end(), 0);
              s.current = 1;
            }
            s.touched.clear();
            mask_of(points[static_cast<size_t>(k)], [&](int source, double w) {
              const ControlStencils::Stencil src = out[source];
              for (int j = 0; j < src.size; ++j) {
                const size_t v = static_cast<size_t>(src.vertex[j]);
                if (s.stamp[v] != s.current) {
                  s.stamp[v] = s.current;
                  s.acc[v] = 0.0;
                  s.touched.push_back(src.vertex[j]);
                }
                s.acc[v] += w * src.weight[j];
              }
            });
            const size_t point = static_cast<size_t>(points[static_cast<size_t>(k)]);
            if (res.vertex.size() + s.touched.size() >
                static_cast<size_t>(std::numeric_limits<int>::max()))
              throw Error(ErrorCode::ResourceLimit,
                          "the affector's limit surface has a stencil block over 2^31 weights");
            out.block[point] = block;
            out.offset[point] = static_cast<int>(res.vertex.size());
            out.size[point] = static_cast<int>(s.touched.size());
            for (int v : s.touched) {
              res.vertex.push_back(v);
              res.weight.push_back(s.acc[static_cast<size_t>(v)]);
            }
          }
          out.blocks[static_cast<size_t>(block)] = res;  // copy-assigned: exact capacity
        }
      },
      tbb::simple_partitioner());
}

}  // namespace

const Far::StencilTableReal<double>* checked_local_points(const Far::PatchTable& patches,
                                                          int refined) {
  const Far::StencilTableReal<double>* local = patches.GetLocalPointStencilTable<double>();
  if (!local) return nullptr;
  const int* sizes = local->GetSizes().data();
  const Far::Index* offsets = local->GetOffsets().data();
  const Far::Index* indices = local->GetControlIndices().data();
  for (int i = 0; i < local->GetNumStencils(); ++i)
    for (int k = 0; k < sizes[i]; ++k)
      if (indices[offsets[i] + k] < 0 || indices[offsets[i] + k] >= refined)
        throw Error(ErrorCode::DegenerateGeometry,
                    "an OpenSubdiv local point refers to a point that is not a refined vertex");
  return local;
}

const ControlStencils& LimitSurfaceImpl::all_stencils() const {
  std::call_once(all_once, [&] {
    // With bilinear end caps nothing reads the local points (every end cap is exact, evaluated
    // from its ring): their stencils stay empty. They are the caps' corner limit points, each over
    // the 2N + 1 points around a corner of valence N, which near a valence-64 pole reach ~130
    // cage vertices apiece: on the UV sphere isolated to depth 2, most of the table's build.
    const int factorized = bilinear_end_caps ? refined_vertices : refined_vertices + local_points;
    std::vector<int> every(static_cast<size_t>(factorized));
    for (size_t i = 0; i < every.size(); ++i) every[i] = static_cast<int>(i);
    every_point = factorize(every);
    for (int p = factorized; p < refined_vertices + local_points; ++p) {
      every_point.block.push_back(0);
      every_point.offset.push_back(0);
      every_point.size.push_back(0);
    }
    all_ready.store(true, std::memory_order_release);
  });
  return every_point;
}

int LimitSurfaceImpl::mask_size(int p) const {
  int n = 0;
  visit_mask(p, [&n](int, double) { ++n; });
  return n;
}

ControlStencils ControlStencils::compact(const std::vector<int>& points) const {
  ControlStencils out;
  out.blocks.resize(1);
  Block& b = out.blocks[0];
  // Sized first: grown insert by insert, the weights were copied into fresh pages a dozen times
  // (8 % of a Deformer build on the UV sphere at 40k).
  size_t total = 0;
  for (const int p : points) total += static_cast<size_t>((*this)[p].size);
  b.vertex.reserve(total);
  b.weight.reserve(total);
  out.block.reserve(points.size());
  out.offset.reserve(points.size());
  out.size.reserve(points.size());
  for (const int p : points) {
    const Stencil s = (*this)[p];
    out.block.push_back(0);
    out.offset.push_back(static_cast<int>(b.vertex.size()));
    out.size.push_back(s.size);
    b.vertex.insert(b.vertex.end(), s.vertex, s.vertex + s.size);
    b.weight.insert(b.weight.end(), s.weight, s.weight + s.size);
  }
  return out;
}

ControlStencils LimitSurfaceImpl::factorize(const std::vector<int>& points) const {
  return factorize_closure(points).compact(points);
}

ControlStencils LimitSurfaceImpl::factorize_closure(const std::vector<int>& points) const {
  const size_t total = static_cast<size_t>(refined_vertices) + static_cast<size_t>(local_points);
  const Far::StencilTableReal<double>* local =
      local_points > 0 ? patches->GetLocalPointStencilTable<double>() : nullptr;
  // What the requested points depend on, down to the cage.
  std::vector<char> needed(total, 0);
  std::vector<int> stack;
  for (int p : points) {
    if (p < 0 || static_cast<size_t>(p) >= total)
      throw make_error(ErrorCode::OutOfRange, "control point ", p, " does not exist");
    if (!needed[static_cast<size_t>(p)]) needed[static_cast<size_t>(p)] = 1, stack.push_back(p);
  }
  while (!stack.empty()) {
    const int p = stack.back();
    stack.pop_back();
    if (p >= refined_vertices && local == nullptr)  // local points reported without stencils
      throw make_error(ErrorCode::OutOfRange, "control point ", p, " has no stencil");
    visit_mask(p, [&](int q, double) {
      if (!needed[static_cast<size_t>(q)]) needed[static_cast<size_t>(q)] = 1, stack.push_back(q);
    });
  }

  // Stencils of the needed points, level by level (the parallel factorization of whole levels,
  // restricted to what is needed), then the local points.
  ControlStencils all;
  all.block.assign(total, 0);
  all.offset.assign(total, 0);
  all.size.assign(total, 1);
  all.blocks.resize(1);  // the cage vertices themselves
  for (int v = 0; v < cage_vertices; ++v) {
    all.offset[static_cast<size_t>(v)] = v;
    all.blocks[0].vertex.push_back(v);
    all.blocks[0].weight.push_back(1.0);
  }
  tbb::enumerable_thread_specific<StencilScratch> scratch;
  for (const LevelMasks& L : levels) {
    std::vector<int> pass[2];
    for (size_t k = 0; k < L.order.size(); ++k) {
      const int p = L.first + L.order[k];
      if (needed[static_cast<size_t>(p)])
        pass[k < static_cast<size_t>(L.from_parents) ? 0 : 1].push_back(p);
    }
    const auto mask_of = [&](int point, const auto& add) {
      const size_t c = static_cast<size_t>(point - L.first);
      for (int e = L.begin[c]; e < L.end[c]; ++e)
        add(L.source[static_cast<size_t>(e)], L.weight[static_cast<size_t>(e)]);
    };
    factorize_points(pass[0], cage_vertices, mask_of, scratch, all);
    factorize_points(pass[1], cage_vertices, mask_of, scratch, all);
  }
  if (local) {
    std::vector<int> local_needed;
    for (size_t p = static_cast<size_t>(refined_vertices); p < total; ++p)
      if (needed[p]) local_needed.push_back(static_cast<int>(p));
    const int* sizes = local->GetSizes().data();
    const Far::Index* offsets = local->GetOffsets().data();
    const Far::Index* indices = local->GetControlIndices().data();
    const double* weights = local->GetWeights().data();
    const auto mask_of = [&](int point, const auto& add) {
      const int i = point - refined_vertices;
      for (int k = 0; k < sizes[i]; ++k) add(indices[offsets[i] + k], weights[offsets[i] + k]);
    };
    factorize_points(local_needed, cage_vertices, mask_of, scratch, all);
  }

  return all;
}

}  // namespace ptf
