// libFuzzer target: affector construction from arbitrary topology and positions, then a bind of a
// few skin points and a deform. The input bytes are read as:
//   vertex count (1 byte, <= 24), face count (1 byte, <= 12), per face a size (3..6) and indices
//   (may be out of range), int8 coordinates (scaled by 1/16, some made non-finite or coincident),
//   crease count and (a, b, sharpness) triples, skin point count and int8 coordinates.
#include <tbb/global_control.h>

#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <new>
#include <vector>

#include "ptframes/ptframes.h"

namespace {
struct Bytes {
  const uint8_t* p;
  size_t n, i = 0;
  uint8_t next() { return i < n ? p[i++] : 0; }
};
}  // namespace

// One thread: every run of a seed explores the same inputs (TBB scheduling would otherwise vary the
// coverage feedback), so CI's fixed-seed run is reproducible.
extern "C" int LLVMFuzzerInitialize(int*, char***) {
  static tbb::global_control one_thread(tbb::global_control::max_allowed_parallelism, 1);
  return 0;
}

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  Bytes b{data, size};
  ptf::Cage cage;
  ptf::CageTopology& t = cage.topology;
  t.vertex_count = b.next() % 25;
  const int faces = b.next() % 13;
  for (int f = 0; f < faces; ++f) {
    const int n = 3 + b.next() % 4;
    t.face_sizes.push_back(n);
    for (int k = 0; k < n; ++k) t.face_vertices.push_back(int(b.next() % (t.vertex_count + 2)) - 1);
  }
  for (int v = 0; v < 3 * t.vertex_count; ++v) {
    const uint8_t c = b.next();
    float x = float(int8_t(c)) / 16.0f;
    if (c == 0x80) x = std::numeric_limits<float>::quiet_NaN();
    if (c == 0x7f) x = std::numeric_limits<float>::infinity();
    cage.positions.push_back(x);
  }
  const int creases = b.next() % 4;
  for (int k = 0; k < creases; ++k)
    t.edge_sharpness.push_back({b.next() % 25, b.next() % 25, float(b.next()) / 16.0f});
  const int points = 1 + b.next() % 8;
  std::vector<float> skin;
  for (int k = 0; k < 3 * points; ++k) skin.push_back(float(int8_t(b.next())) / 8.0f);
  t.boundary = (b.next() & 1) ? ptf::BoundaryInterpolation::EdgeAndCorner
                              : ptf::BoundaryInterpolation::EdgeOnly;
  try {
    ptf::LimitSurfaceOptions so;
    so.isolation_level = 4;
    so.smooth_level = 3;
    auto surface = ptf::LimitSurface::create(cage.topology, so);
    ptf::BindOptions o;
    o.tessellation_rate = 2;
    ptf::BindInputs bi;
    bi.cage_positions = cage.positions;
    auto table = std::make_shared<const ptf::BindTable>(ptf::bind(*surface, skin, bi, o));
    ptf::Deformer deformer(table, surface);
    std::vector<float> posed = cage.positions;
    for (size_t i = 0; i < posed.size(); ++i) posed[i] += 0.1f * float(i % 7);
    ptf::DeformInputs in;
    in.cage_positions = posed;
    std::vector<float> out(skin.size());
    deformer.deform(in, out);
    for (float x : out)
      if (!std::isfinite(x)) __builtin_trap();  // the contract: finite input, finite output
  } catch (const ptf::Error&) {
  } catch (const std::bad_alloc&) {
  }
  return 0;
}
