// Bind and deform throughput of the core (Google Benchmark). Reports ns per skin vertex.
//
//   build/bin/ptf_core_benchmark                       everything (minutes: the 1M binds dominate)
//   build/bin/ptf_core_benchmark --benchmark_filter=Deform
//
// Real-shaped cages first (what riggers bind to), read from the OBJ files in $PTF_BENCHMARK_CAGES
// (default: the build's benchmark_cages/, written by scripts/benchmark_cages.py at build time, and
// suzanne.obj when scripts/ptf_benchmark_blender.py --export-cages put it there):
//   "body" — a quad-dominant torso tube, 716 quads, 84 extraordinary vertices of valence 3 and 5,
//            three open boundaries; "uvsphere" — Blender's UV sphere (two valence-64 triangle
//            poles); "catmark_car", "catmark_pawn" — OpenSubdiv's regression shapes (creases).
//   Skin: N of the vertices of the cage's subdivision (limit positions on every ptex face's grid,
//   cage vertices and ptex borders included), 0.1-1 % of the cage's size outside the surface, in
//   a Subdivision Surface's vertex order: the skins the Blender benchmark binds (surface_skin).
// Then the two limits, tori:
//   "regular" — a 32 x 32 quad torus (1024 faces, every vertex valence 4);
//   "irregular" — the same torus with every quad split in two triangles (2048 faces, every
//   vertex extraordinary for Catmull-Clark, every ptex face an n-gon sub-quad).
//   Skin: N points on a torus shell 0.05 outside the cage's tube, in scanline order.
#include <benchmark/benchmark.h>
#include <tbb/task_arena.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <memory>
#include <random>
#include <string>
#include <vector>

#include "ptframes/mesh_io.h"
#include "ptframes/ptframes.h"

namespace {

/// The benchmarks' limit surface cache, as a host (the modifier) keeps one for its session.
ptf::LimitSurfaceCache& surfaces() {
  static ptf::LimitSurfaceCache cache;
  return cache;
}

/// A bind as hosts do it (and as BM_Bind times it): the cage's limit surface from the cache (the
/// live one while a deformer holds it), then the bind.
ptf::BindTable bind_cage(const ptf::Cage& cage, ptf::Span<const float> skin) {
  ptf::BindInputs in;
  in.cage_positions = cage.positions;
  return ptf::bind(*surfaces().get(cage.topology), skin, in);
}

/// The limit surface of a table (the live one while a deformer of the table holds it).
std::shared_ptr<const ptf::LimitSurface> surface_of(const ptf::BindTable& table) {
  return surfaces().get(table.rest_cage().topology, table.surface_options());
}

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

/// Appends the point `distance` off the surface along its normal (the point itself where the
/// derivatives define no normal).
void push_off_surface(const ptf::SurfaceSample& s, double distance, std::vector<float>& P) {
  const double N[3] = {s.Du[1] * s.Dv[2] - s.Du[2] * s.Dv[1], s.Du[2] * s.Dv[0] - s.Du[0] * s.Dv[2],
                       s.Du[0] * s.Dv[1] - s.Du[1] * s.Dv[0]};
  const double len = std::sqrt(N[0] * N[0] + N[1] * N[1] + N[2] * N[2]);
  const double d = len > 0 ? distance / len : 0.0;
  for (int c = 0; c < 3; ++c) P.push_back(float(s.P[c] + d * N[c]));
}

/// `count` points near the limit surface of `cage`, made as the Blender benchmark makes its skins
/// (scripts/ptf_benchmark_blender.py): the vertices of the cage's subdivision at the first level
/// that has `count` of them (limit positions on every ptex face's grid, its (0,0) corner and
/// u = 0, v = 0 borders included, so points sit exactly on cage vertices and ptex borders), a
/// random `count` of them, each moved outward along its normal by 0.1 to 1 % of the cage's
/// bounding-box diagonal; in the order a Subdivision Surface numbers them (cage vertices, then
/// edge points, then face interiors), so the writes of a deform scatter as they do in Blender.
std::vector<float> surface_skin(const ptf::Cage& cage, size_t count) {
  const auto surface = ptf::LimitSurface::create(cage.topology);
  std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
  surface->compute_control_points(cage.positions.data(), cp.data());
  float lo[3] = {1e30f, 1e30f, 1e30f}, hi[3] = {-1e30f, -1e30f, -1e30f};
  for (size_t i = 0; i < cage.positions.size(); ++i)
    lo[i % 3] = std::min(lo[i % 3], cage.positions[i]),
           hi[i % 3] = std::max(hi[i % 3], cage.positions[i]);
  const double diag = std::hypot(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]);
  const int nptex = surface->ptex_face_count();
  // Per ptex face an r x r grid (half-open: u, v in [0, 1) in steps of 1/r): r = m on a quad's
  // face, m / 2 on an n-gon's sub-quads (a level subdivides a quad into 4 faces, an n-gon into n),
  // m the first power of two that makes `count` points.
  const ptf::CageTopology& t = cage.topology;
  std::vector<int> halved(static_cast<size_t>(nptex), 0);
  for (int f = 0; f < static_cast<int>(t.face_sizes.size()); ++f)
    if (t.face_sizes[f] != 4)
      for (int k = 0; k < t.face_sizes[f]; ++k)
        halved[size_t(surface->first_ptex_of_face(f) + k)] = 1;
  auto points_at = [&](int m) {
    size_t total = 0;
    for (int p = 0; p < nptex; ++p)
      total += size_t(std::max(1, m >> halved[size_t(p)]) * std::max(1, m >> halved[size_t(p)]));
    return total;
  };
  int m = 1;
  while (points_at(m) < count) m *= 2;
  struct Site {
    int ptex, i, j, r;
  };
  std::vector<Site> sites[3];  // cage-vertex corners, border points, interiors
  for (int p = 0; p < nptex; ++p) {
    const int r = std::max(1, m >> halved[size_t(p)]);
    for (int j = 0; j < r; ++j)
      for (int i = 0; i < r; ++i)
        sites[(i == 0 && j == 0) ? 0 : (i == 0 || j == 0) ? 1 : 2].push_back({p, i, j, r});
  }
  std::vector<Site> all;
  for (const auto& k : sites) all.insert(all.end(), k.begin(), k.end());
  std::mt19937 rng(1234);
  std::vector<size_t> pick(all.size());
  for (size_t i = 0; i < pick.size(); ++i) pick[i] = i;
  std::shuffle(pick.begin(), pick.end(), rng);
  pick.resize(std::min(count, pick.size()));
  std::sort(pick.begin(), pick.end());
  std::uniform_real_distribution<double> off(0.001, 0.01);
  std::vector<float> P;
  P.reserve(3 * count);
  for (const size_t k : pick) {
    const Site& x = all[k];
    ptf::SurfaceSample s;
    surface->evaluate(cp.data(), {x.ptex, double(x.i) / x.r, double(x.j) / x.r}, s);
    push_off_surface(s, off(rng) * diag, P);
  }
  return P;
}

void per_vertex(benchmark::State& state, size_t n) {
  // Seconds per vertex; the console shows it with an SI prefix ("42.1n" = 42.1 ns).
  state.counters["per_vertex"] = benchmark::Counter(
      double(n), benchmark::Counter::kIsIterationInvariantRate | benchmark::Counter::kInvert);
}

/// `count` points near the limit surface either all within 1/8 of a ptex face of an interior
/// extraordinary vertex (the deep patches around it) or all in quads whose whole neighbourhood is
/// regular (one bicubic patch each): what a vertex costs on each kind of patch.
std::vector<float> placed_skin(const ptf::Cage& cage, size_t count, bool near_extraordinary) {
  const ptf::CageTopology& t = cage.topology;
  const auto surface = ptf::LimitSurface::create(t);
  std::vector<double> cp(3 * static_cast<size_t>(surface->control_point_count()));
  surface->compute_control_points(cage.positions.data(), cp.data());
  // Valence and boundary per vertex from the edges' face counts.
  std::map<std::pair<int, int>, int> edge_faces;
  std::vector<std::vector<int>> vertex_faces(static_cast<size_t>(t.vertex_count));
  std::vector<int> offset(1, 0);
  for (int f = 0; f < t.face_count(); ++f) offset.push_back(offset.back() + t.face_sizes[f]);
  for (int f = 0; f < t.face_count(); ++f)
    for (int k = 0; k < t.face_sizes[f]; ++k) {
      const int a = t.face_vertices[offset[f] + k];
      const int b = t.face_vertices[offset[f] + (k + 1) % t.face_sizes[f]];
      ++edge_faces[{std::min(a, b), std::max(a, b)}];
      vertex_faces[static_cast<size_t>(a)].push_back(f);
    }
  std::vector<int> valence(static_cast<size_t>(t.vertex_count), 0);
  std::vector<char> boundary(static_cast<size_t>(t.vertex_count), 0);
  for (const auto& [e, n] : edge_faces) {
    ++valence[static_cast<size_t>(e.first)], ++valence[static_cast<size_t>(e.second)];
    if (n == 1)
      boundary[static_cast<size_t>(e.first)] = boundary[static_cast<size_t>(e.second)] = 1;
  }
  auto regular = [&](int v) { return valence[size_t(v)] == 4 && !boundary[size_t(v)]; };
  // Sample regions: (ptex face, u0, v0, extent).
  struct Region {
    int ptex;
    double u0, v0, extent;
  };
  std::vector<Region> regions;
  static const double corner_uv[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
  for (int f = 0; f < t.face_count(); ++f) {
    const int n = t.face_sizes[f];
    if (near_extraordinary) {
      for (int k = 0; k < n; ++k) {
        const int v = t.face_vertices[offset[f] + k];
        if (boundary[size_t(v)] || valence[size_t(v)] == 4) continue;
        // Quads: the corner of the one ptex face; n-gons: the (0,0) corner of sub-quad k.
        const int ptex = surface->first_ptex_of_face(f) + (n == 4 ? 0 : k);
        const double* c = corner_uv[n == 4 ? k : 0];
        regions.push_back({ptex, c[0] * (1 - 0.125), c[1] * (1 - 0.125), 0.125});
      }
    } else if (n == 4) {
      bool all = true;
      for (int k = 0; k < 4 && all; ++k)
        for (int g : vertex_faces[size_t(t.face_vertices[offset[f] + k])])
          for (int j = 0; j < t.face_sizes[g] && all; ++j)
            all = regular(t.face_vertices[offset[g] + j]) && t.face_sizes[g] == 4;
      if (all) regions.push_back({surface->first_ptex_of_face(f), 0, 0, 1});
    }
  }
  std::mt19937 rng(99);
  std::uniform_real_distribution<double> unit(0, 1), off(-0.01, 0.01);
  std::vector<float> P;
  P.reserve(3 * count);
  for (size_t i = 0; i < count && !regions.empty(); ++i) {
    const Region& r = regions[i * regions.size() / count];
    ptf::SurfaceSample s;
    surface->evaluate(cp.data(), {r.ptex, r.u0 + r.extent * unit(rng), r.v0 + r.extent * unit(rng)},
                      s);
    push_off_surface(s, off(rng), P);
  }
  return P;
}

/// A pose of the modifier's default: one frame type for every vertex (no weight arrays read or
/// validated, as when the binding's default weights are one frame type), offsets from the
/// bind-time skin; POLY_TRANSLATION unless told.
ptf::DeformInputs uniform_pose(const std::vector<float>& skin, const std::vector<float>& posed,
                               ptf::FrameType type = ptf::FrameType::PolyTranslation) {
  ptf::DeformInputs in;
  in.cage_positions = posed;
  in.skin_positions = skin;
  const ptf::FrameWeights w = ptf::frame_type_weights(type);
  in.uniform_translation_weight = w.translation;
  in.uniform_rotation_weight = w.rotation;
  in.offsets = ptf::OffsetSource::Bind;
  return in;
}

/// A posed cage: every vertex moved by a smooth field (0.1 of the cage's size at most).
std::vector<float> posed_cage(const ptf::Cage& c) {
  std::vector<float> posed = c.positions;
  for (size_t i = 0; i < posed.size(); i += 3) posed[i + 2] += 0.2f * std::sin(posed[i]);
  return posed;
}

/// Per-vertex cost by patch kind on one cage: a skin bound near extraordinary vertices against one
/// on regular patches (same count, one thread, the modifier's default pose).
void BM_DeformPlacement(benchmark::State& state, const ptf::Cage* cage, bool near_extraordinary,
                        size_t n) {
  const std::vector<float> skin = placed_skin(*cage, n, near_extraordinary);
  auto table = std::make_shared<ptf::BindTable>(bind_cage(*cage, skin));
  const ptf::Deformer d(table, surface_of(*table));
  const std::vector<float> posed = posed_cage(*cage);
  std::vector<float> out(skin.size());
  const ptf::DeformInputs in = uniform_pose(skin, posed);
  tbb::task_arena arena(1);
  for (auto _ : state) arena.execute([&] { d.deform(in, out); });
  per_vertex(state, skin.size() / 3);
  const ptf::DeformerStats st = d.stats();
  state.counters["stencil_share"] = double(st.stencil_vertices) / double(st.bound_vertices);
  state.counters["runtime_bytes_per_vertex"] = double(st.runtime_bytes) / double(st.bound_vertices);
  state.counters["surface_depth"] = st.surface_depth;  // 6: the surface's deeper copy
}

/// A benchmark cage and how its skins are made.
struct BenchCage {
  std::string name;
  ptf::Cage cage;
  bool torus = false;  ///< skins on the torus shell (the tori) or near the limit surface
};

std::vector<BenchCage>& cages() {
  static std::vector<BenchCage> all;
  return all;
}

void load_cages() {
  const char* env = std::getenv("PTF_BENCHMARK_CAGES");
  const std::filesystem::path dir = env ? env : PTF_DEFAULT_BENCHMARK_CAGES;
  // The real-shaped cages lead, in this order; any other OBJ in the folder follows.
  std::vector<std::string> names = {"body", "uvsphere", "suzanne", "catmark_car", "catmark_pawn"};
  std::error_code ec;
  for (const auto& e : std::filesystem::directory_iterator(dir, ec))
    if (e.path().extension() == ".obj" &&
        std::find(names.begin(), names.end(), e.path().stem().string()) == names.end())
      names.push_back(e.path().stem().string());
  for (const std::string& name : names) {
    const std::filesystem::path path = dir / (name + ".obj");
    if (!std::filesystem::exists(path)) continue;
    cages().push_back({name, ptf::read_obj_cage(path.string()), false});
  }
  cages().push_back({"regular", torus_cage(32, false), true});
  cages().push_back({"irregular", torus_cage(32, true), true});
}

struct Bound {
  std::vector<float> skin;
  std::shared_ptr<const ptf::BindTable> table;
  std::unique_ptr<ptf::Deformer> deformer;
};

std::vector<float> skin_for(const BenchCage& c, size_t n) {
  return c.torus ? torus_skin(n) : surface_skin(c.cage, n);
}

/// Bindings are built once per (cage, size) and shared by the deform benchmarks.
Bound& bound(const BenchCage& c, size_t n) {
  static std::map<std::pair<std::string, size_t>, Bound> cache;
  Bound& b = cache[{c.name, n}];
  if (!b.table) {
    b.skin = skin_for(c, n);
    b.table = std::make_shared<ptf::BindTable>(bind_cage(c.cage, b.skin));
    b.deformer = std::make_unique<ptf::Deformer>(b.table, surface_of(*b.table));
  }
  return b;
}

void BM_Bind(benchmark::State& state, const BenchCage* c, size_t n, int threads) {
  const std::vector<float> skin = skin_for(*c, n);
  tbb::task_arena arena(threads);
  for (auto _ : state) arena.execute([&] { benchmark::DoNotOptimize(bind_cage(c->cage, skin)); });
  per_vertex(state, n);
  state.SetLabel(c->name + " cage");
}

void BM_Deform(benchmark::State& state, const BenchCage* c, size_t n, int threads,
               ptf::FrameType type, bool from_input) {
  Bound& b = bound(*c, n);
  const std::vector<float> posed = posed_cage(c->cage);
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
  state.SetLabel(c->name + " cage, " + ptf::frame_type_name(type) +
                 (from_input ? ", offsets from input" : ", offsets from bind") + ", " +
                 b.deformer->kernel_isa());
}

void BM_DeformUniform(benchmark::State& state, const BenchCage* c, size_t n, int threads,
                      ptf::FrameType type) {
  Bound& b = bound(*c, n);
  const std::vector<float> posed = posed_cage(c->cage);
  std::vector<float> out(3 * n);
  const ptf::DeformInputs in = uniform_pose(b.skin, posed, type);
  tbb::task_arena arena(threads);
  for (auto _ : state) arena.execute([&] { b.deformer->deform(in, out); });
  per_vertex(state, n);
  const ptf::DeformerStats st = b.deformer->stats();
  state.counters["stencil_share"] = double(st.stencil_vertices) / double(st.bound_vertices);
  state.counters["runtime_bytes_per_vertex"] = double(st.runtime_bytes) / double(st.bound_vertices);
  state.counters["pose_points"] = double(st.pose_points);
  state.counters["pose_weights"] = double(st.pose_weights);
  state.SetLabel(c->name + " cage, uniform " + ptf::frame_type_name(type) + ", " +
                 b.deformer->kernel_isa());
}

/// BM_DeformUniform with the caches flushed before every pose (64 MB written, untimed): what a
/// frame costs when the rest of an application's frame has evicted the deformer's data, as a DCC's
/// evaluation of everything else does between two evaluations of the modifier.
void BM_DeformUniformCold(benchmark::State& state, const BenchCage* c, size_t n, int threads) {
  Bound& b = bound(*c, n);
  const std::vector<float> posed = posed_cage(c->cage);
  std::vector<float> out(3 * n);
  std::vector<char> flush(64u << 20);
  const ptf::DeformInputs in = uniform_pose(b.skin, posed);
  tbb::task_arena arena(threads);
  char pass = 0;
  for (auto _ : state) {
    state.PauseTiming();
    std::memset(flush.data(), ++pass, flush.size());
    benchmark::ClobberMemory();
    state.ResumeTiming();
    arena.execute([&] { b.deformer->deform(in, out); });
  }
  per_vertex(state, n);
  state.SetLabel(c->name + " cage, uniform POLY_TRANSLATION, caches flushed");
}

/// Building the runtime cache of a binding from its table (slots, rest frames) while the cage's
/// limit surface is alive (held by the deform benchmarks' deformer), as for a second modifier on
/// the same affector; a first one after a file load adds BM_LimitSurface.
void BM_DeformerBuild(benchmark::State& state, const BenchCage* c, size_t n, int threads) {
  Bound& b = bound(*c, n);
  tbb::task_arena arena(threads);
  for (auto _ : state)
    arena.execute([&] { benchmark::DoNotOptimize(ptf::Deformer(b.table, surface_of(*b.table))); });
  per_vertex(state, n);
  state.SetLabel(c->name + " cage");
}

/// Building a cage's limit surface (OpenSubdiv refinement, patches, stencils), cold:
/// LimitSurface::create always builds (only a LimitSurfaceCache shares).
void BM_LimitSurface(benchmark::State& state, const BenchCage* c) {
  for (auto _ : state) benchmark::DoNotOptimize(ptf::LimitSurface::create(c->cage.topology));
  state.SetLabel(c->name + " cage, " + std::to_string(c->cage.topology.face_count()) + " faces");
}

std::string args_name(const char* bm, const BenchCage& c, size_t n, int threads) {
  return std::string(bm) + "/" + c.name + "/vertices:" + std::to_string(n) +
         "/threads:" + std::to_string(threads);
}

void register_all() {
  const std::vector<size_t> real_sizes = {10000, 40000, 100000, 1000000};
  const std::vector<size_t> torus_sizes = {10000, 100000, 1000000};
  for (const BenchCage& c : cages())
    benchmark::RegisterBenchmark(("BM_LimitSurface/" + c.name).c_str(), BM_LimitSurface, &c)
        ->Unit(benchmark::kMillisecond)
        ->Iterations(3);
  for (const BenchCage& c : cages())
    for (size_t n : c.torus ? torus_sizes : real_sizes)
      for (int t : {1, 2})
        benchmark::RegisterBenchmark(args_name("BM_Bind", c, n, t).c_str(), BM_Bind, &c, n, t)
            ->Unit(benchmark::kMillisecond)
            ->Iterations(1)
            ->Repetitions(1);
  for (const BenchCage& c : cages())
    for (size_t n : c.torus ? torus_sizes : real_sizes)
      for (int t : {1, 2}) {
        for (int type : {2, 0, 1})  // POLY_TRANSLATION first: the figures quoted as the default
          benchmark::RegisterBenchmark(
              (args_name("BM_DeformUniform", c, n, t) + "/type:" + std::to_string(type)).c_str(),
              BM_DeformUniform, &c, n, t, static_cast<ptf::FrameType>(type))
              ->Unit(benchmark::kMillisecond)
              ->MinTime(0.2)
              ->UseRealTime();
        benchmark::RegisterBenchmark(args_name("BM_DeformUniformCold", c, n, t).c_str(),
                                     BM_DeformUniformCold, &c, n, t)
            ->Unit(benchmark::kMillisecond)
            ->MinTime(0.2)
            ->UseRealTime();
        for (int type : {0, 1, 2})
          for (int input : {0, 1})
            benchmark::RegisterBenchmark(
                (args_name("BM_Deform", c, n, t) + "/type:" + std::to_string(type) +
                 "/input:" + std::to_string(input))
                    .c_str(),
                BM_Deform, &c, n, t, static_cast<ptf::FrameType>(type), input != 0)
                ->Unit(benchmark::kMillisecond)
                ->MinTime(0.2)
                ->UseRealTime();
      }
  for (const BenchCage& c : cages())
    if (!c.torus)
      for (bool near : {true, false})
        benchmark::RegisterBenchmark(
            ("BM_DeformPlacement/" + c.name + (near ? "/near_extraordinary" : "/regular_patches") +
             "/vertices:40000/threads:1")
                .c_str(),
            BM_DeformPlacement, &c.cage, near, size_t(40000))
            ->Unit(benchmark::kMillisecond)
            ->MinTime(0.2)
            ->UseRealTime();
  for (const BenchCage& c : cages())
    for (size_t n : c.torus ? torus_sizes : real_sizes)
      for (int t : {1, 2})
        benchmark::RegisterBenchmark(args_name("BM_DeformerBuild", c, n, t).c_str(),
                                     BM_DeformerBuild, &c, n, t)
            ->Unit(benchmark::kMillisecond)
            ->Iterations(1)
            ->Repetitions(1);
}

}  // namespace

int main(int argc, char** argv) {
  load_cages();
  register_all();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
