// bind: closest points of the limit surface for every skin vertex, and the table that records them.
//
// 1. The closest-point index (closest_point_index.h): every ptex face tessellated, its cells in an
//    Embree scene; a point query gives each skin vertex start locations, one per ptex face that
//    could hold its closest point.
// 2. The projection (limit_projection.h): Newton on the limit surface from each start, following
//    the minimum across ptex borders.
// 3. Here: the inputs checked, the index sized to the skin, the vertices searched in fixed blocks
//    (deterministic whatever the thread count), progress and cancellation, the BindTable.
#include <tbb/blocked_range.h>
#include <tbb/parallel_for.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstring>
#include <new>
#include <string>

#include "closest_point_index.h"
#include "limit_projection.h"
#include "make_error.h"
#include "ptframes/bind_table.h"
#include "ptframes/error.h"
#include "scalar_rules.h"
#include "vec.h"

namespace ptf {

namespace {

/// Grid cells per ptex face edge of the closest-point index: the option, or by skin vertices per
/// ptex face. Measured on 1024- and 10000-quad and 968- and 10082-triangle cages with 10k..1M
/// skins: these thresholds pick the fastest rate or one within 5 % of it (the index is built per
/// ptex face, searched per vertex, so sparse skins want a coarse one).
int tessellation_rate(const BindOptions& opt, size_t n, int ptex_faces) {
  if (opt.tessellation_rate > 0) return opt.tessellation_rate;
  const double per_ptex = double(n) / ptex_faces;
  return per_ptex < 2 ? 1 : per_ptex < 20 ? 2 : per_ptex < 200 ? 3 : 4;
}

/// Throws Error(ResourceLimit) when the bind's estimate (the search index's grid points,
/// triangles and cell bounds, the control points and the per-vertex results) exceeds the option's
/// memory limit (0: none).
void check_memory_budget(const LimitSurface& surface, size_t n, int rate, const BindOptions& opt) {
  if (opt.memory_limit_bytes <= 0) return;
  const double nptex = surface.ptex_face_count();
  const double index = nptex * double(ClosestPointIndex::bytes_per_ptex(rate));
  const double total = index + double(surface.control_point_count()) * 24 + double(n) * 64;
  if (total > double(opt.memory_limit_bytes))
    throw make_error(ErrorCode::ResourceLimit, "binding needs about ", int64_t(total / 1e6),
                     " MB (search index ", int64_t(index / 1e6), " MB for ", int64_t(nptex),
                     " ptex faces at tessellation rate ", rate, "), over the limit of ",
                     opt.memory_limit_bytes / 1000000, " MB");
}

/// Closest points of skin vertices [b0, b1), in order, each query starting from the previous
/// vertex's closest point. Vertices within max_f (half the squared max distance) get their
/// location; one whose search found no finite point lowers `lost` to its index.
void search_block(const LimitSurface& surface, const double* cp, const ClosestPointIndex& index,
                  Span<const float> skin, size_t b0, size_t b1, double max_f, int max_iterations,
                  std::vector<BoundLocation>& locations, std::atomic<size_t>& lost) {
  double near[3];
  SurfaceLocation near_at;
  bool have_near = false;  // the previous vertex found a closest point
  for (size_t i = b0; i < b1; ++i) {
    const double x[3] = {skin[3 * i], skin[3 * i + 1], skin[3 * i + 2]};
    const LocalMin m = closest_point(
        surface, cp, x, index.starts(x, have_near ? near : nullptr, near_at), max_iterations);
    have_near = m.at.ptex_face >= 0 && std::isfinite(m.f);
    std::memcpy(near, m.P, sizeof near);
    near_at = m.at;
    if (m.f <= max_f) {
      locations[i] = {m.at.ptex_face, float(m.at.u), float(m.at.v)};
    } else if (!have_near) {
      size_t seen = lost.load();
      while (i < seen && !lost.compare_exchange_weak(seen, i)) {
      }
    }
  }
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
    rules::check_unit_weights(in.translation_weights, n, "translation weight");
    rules::check_unit_weights(in.rotation_weights, n, "rotation weight");

    const int rate = tessellation_rate(opt, n, surface.ptex_face_count());
    check_memory_budget(surface, n, rate, opt);
    std::vector<double> cp(3 * static_cast<size_t>(surface.control_point_count()));
    surface.compute_control_points(in.cage_positions.data, cp.data());
    const ClosestPointIndex index(surface, cp.data(), rate);

    std::vector<BoundLocation> locations(n);
    // A vertex whose search found no finite closest point is an error, never a silently unbound
    // vertex; the lowest such index is reported, whatever the thread count.
    std::atomic<size_t> lost{n};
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
                            const size_t b0 = begin + blk * kBlock;
                            search_block(surface, cp.data(), index, skin, b0,
                                         std::min(end, b0 + kBlock), max_f,
                                         opt.max_newton_iterations, locations, lost);
                          }
                        });
      if (lost.load() < n)
        throw make_error(ErrorCode::DegenerateGeometry, "skin vertex ", lost.load(),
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
    throw make_error(ErrorCode::ResourceLimit, "out of memory while binding ", skin.size / 3,
                     " skin vertices");
  }
}

}  // namespace ptf
