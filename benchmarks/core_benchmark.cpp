// Bind and deform throughput of the core (Google Benchmark). Reports ns per skin vertex.
//
//   build/bin/ptf_core_benchmark                       everything (minutes: the 1M binds dominate)
//   build/bin/ptf_core_benchmark --benchmark_filter=Deform
//
// Cages: "regular" — a 32 x 32 quad torus (1024 faces, every vertex valence 4);
//        "irregular" — the same torus with every quad split in two triangles (2048 faces, every
//        vertex extraordinary for Catmull-Clark, every ptex face an n-gon sub-quad).
// Skins: N points on a torus shell 0.05 outside the cage's tube, in scanline order.
#include <benchmark/benchmark.h>
#include <tbb/task_arena.h>

#include <cmath>
#include <map>
#include <memory>

#include "ptframes/ptframes.h"

namespace {

ptf::Cage torus_cage(int n, bool triangulate) {
  const double R = 2.0, r = 0.7;
  ptf::Cage c;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const double a = 2 * M_PI * i / n, b = 2 * M_PI * j / n;
      c.positions.insert(c.positions.end(),
                         {float((R + r * std::cos(b)) * std::cos(a)),
                          float((R + r * std::cos(b)) * std::sin(a)), float(r * std::sin(b))});
    }
  c.topology.vertex_count = n * n;
  for (int j = 0; j < n; ++j)
    for (int i = 0; i < n; ++i) {
      const int i1 = (i + 1) % n, j1 = (j + 1) % n;
      const int q[4] = {j * n + i, j * n + i1, j1 * n + i1, j1 * n + i};
      if (triangulate) {
        c.topology.face_sizes.insert(c.topology.face_sizes.end(), {3, 3});
        c.topology.face_vertices.insert(c.topology.face_vertices.end(),
                                        {q[0], q[1], q[2], q[0], q[2], q[3]});
      } else {
        c.topology.face_sizes.push_back(4);
        c.topology.face_vertices.insert(c.topology.face_vertices.end(), q, q + 4);
      }
    }
  return c;
}

std::vector<float> torus_skin(size_t count) {
  const int side = static_cast<int>(std::ceil(std::sqrt(double(count))));
  std::vector<float> P;
  P.reserve(3 * count);
  for (size_t k = 0; k < count; ++k) {
    const double a = 2 * M_PI * double(k % side) / side, b = 2 * M_PI * double(k / side) / side;
    const double R = 2.0, r = 0.75 * 0.94;  // near the limit surface (which shrinks the cage tube)
    P.insert(P.end(), {float((R + r * std::cos(b)) * std::cos(a)),
                       float((R + r * std::cos(b)) * std::sin(a)), float(r * std::sin(b))});
  }
  return P;
}

const ptf::Cage& cage(bool irregular) {
  static const ptf::Cage regular = torus_cage(32, false), tri = torus_cage(32, true);
  return irregular ? tri : regular;
}

struct Bound {
  std::vector<float> skin;
  std::shared_ptr<const ptf::BindTable> table;
  std::unique_ptr<ptf::Deformer> deformer;
};

/// Bindings are built once per (cage, size) and shared by the deform benchmarks.
Bound& bound(bool irregular, size_t n) {
  static std::map<std::pair<bool, size_t>, Bound> cache;
  Bound& b = cache[{irregular, n}];
  if (!b.table) {
    b.skin = torus_skin(n);
    b.table = std::make_shared<ptf::BindTable>(ptf::bind_to_limit_surface(cage(irregular), b.skin));
    b.deformer = std::make_unique<ptf::Deformer>(b.table);
  }
  return b;
}

void per_vertex(benchmark::State& state, size_t n) {
  // Seconds per vertex; the console shows it with an SI prefix ("42.1n" = 42.1 ns).
  state.counters["per_vertex"] = benchmark::Counter(
      double(n), benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}

void BM_Bind(benchmark::State& state) {
  const bool irregular = state.range(0);
  const size_t n = static_cast<size_t>(state.range(1));
  const int threads = static_cast<int>(state.range(2));
  const std::vector<float> skin = torus_skin(n);
  tbb::task_arena arena(threads);
  for (auto _ : state)
    arena.execute(
        [&] { benchmark::DoNotOptimize(ptf::bind_to_limit_surface(cage(irregular), skin)); });
  per_vertex(state, n);
  state.SetLabel(std::string(irregular ? "irregular" : "regular") + " cage");
}

void BM_Deform(benchmark::State& state) {
  const bool irregular = state.range(0);
  const size_t n = static_cast<size_t>(state.range(1));
  const int threads = static_cast<int>(state.range(2));
  const ptf::FrameType type = static_cast<ptf::FrameType>(state.range(3));
  const bool from_input = state.range(4);
  Bound& b = bound(irregular, n);
  std::vector<float> posed = cage(irregular).positions;
  for (size_t i = 0; i < posed.size(); i += 3) posed[i + 2] += 0.2f * std::sin(posed[i]);
  const ptf::FrameWeights w = ptf::frame_type_weights(type);
  const std::vector<float> tw(n, w.translation), rw(n, w.rotation);
  std::vector<float> out(3 * n);
  ptf::DeformInputs in;
  in.cage_positions = posed;
  in.skin_positions = b.skin;
  // Per-vertex weight arrays (a painted skin) in both cases; offsets from the bind-time skin (the
  // modifier's default, Surface Deform semantics) or from the input (dynamic bind).
  in.translation_weights = tw;
  in.rotation_weights = rw;
  in.offsets = from_input ? ptf::OffsetSource::Input : ptf::OffsetSource::Bind;
  tbb::task_arena arena(threads);
  for (auto _ : state) arena.execute([&] { b.deformer->deform(in, out); });
  per_vertex(state, n);
  state.SetLabel(std::string(irregular ? "irregular" : "regular") + " cage, " +
                 ptf::frame_type_name(type) +
                 (from_input ? ", offsets from input" : ", offsets from bind") + ", " +
                 b.deformer->kernel_isa());
}

/// Building the runtime cache of a binding from its table (slots, rest frames) while the cage's
/// limit surface is alive (held by the deform benchmarks' deformer), as for a second modifier on
/// the same affector; a first one after a file load adds BM_LimitSurface.
void BM_DeformerBuild(benchmark::State& state) {
  const bool irregular = state.range(0);
  const size_t n = static_cast<size_t>(state.range(1));
  const int threads = static_cast<int>(state.range(2));
  Bound& b = bound(irregular, n);
  tbb::task_arena arena(threads);
  for (auto _ : state) arena.execute([&] { benchmark::DoNotOptimize(ptf::Deformer(b.table)); });
  per_vertex(state, n);
  state.SetLabel(std::string(irregular ? "irregular" : "regular") + " cage");
}

/// Building a cage's limit surface (OpenSubdiv refinement, patches, stencils), cold: registered
/// first, so no other benchmark holds a surface that LimitSurface::create could share.
void BM_LimitSurface(benchmark::State& state) {
  const bool irregular = state.range(0);
  for (auto _ : state)
    benchmark::DoNotOptimize(ptf::LimitSurface::create(cage(irregular).topology));
  state.SetLabel(std::string(irregular ? "irregular" : "regular") + " cage, " +
                 std::to_string(cage(irregular).topology.face_count()) + " faces");
}

void bind_args(benchmark::internal::Benchmark* b) {
  b->ArgNames({"irregular", "vertices", "threads"});
  for (int irr : {0, 1})
    for (int n : {10000, 100000, 1000000})
      for (int t : {1, 2}) b->Args({irr, n, t});
  b->Unit(benchmark::kMillisecond)->Iterations(1)->Repetitions(1);
}
void deform_args(benchmark::internal::Benchmark* b) {
  b->ArgNames({"irregular", "vertices", "threads", "type", "input"});
  for (int irr : {0, 1})
    for (int n : {10000, 100000, 1000000})
      for (int t : {1, 2})
        for (int type : {0, 1, 2})
          for (int input : {0, 1}) b->Args({irr, n, t, type, input});
  b->Unit(benchmark::kMillisecond)->MinTime(0.2);
}

BENCHMARK(BM_LimitSurface)
    ->ArgName("irregular")
    ->Arg(0)
    ->Arg(1)
    ->Unit(benchmark::kMillisecond)
    ->Iterations(3);
BENCHMARK(BM_Bind)->Apply(bind_args);
BENCHMARK(BM_Deform)->Apply(deform_args);
BENCHMARK(BM_DeformerBuild)->Apply(bind_args);

}  // namespace

BENCHMARK_MAIN();
