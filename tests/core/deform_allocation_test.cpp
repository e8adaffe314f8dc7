// The deform hot path allocates nothing proportional to the skin, and after the first frame next to
// nothing at all: every heap byte operator new hands out during deform() is counted. (A separate
// test binary: it replaces the global operator new.)
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>
#include <new>

#include "fixtures.h"
#include "ptframes/deformer.h"

namespace {
std::atomic<size_t> g_bytes{0};
std::atomic<bool> g_counting{false};
}  // namespace

void* operator new(size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) g_bytes.fetch_add(n, std::memory_order_relaxed);
  if (void* p = std::malloc(n ? n : 1)) return p;
  throw std::bad_alloc();
}
void operator delete(void* p) noexcept {
  std::free(p);
}
void operator delete(void* p, size_t) noexcept {
  std::free(p);
}

namespace ptf {
namespace {

TEST(DeformAllocation, NothingProportionalToTheSkinPerFrame) {
  const Cage cage = test::torus(16, 12);
  const size_t n = 200000;
  const std::vector<float> skin = test::random_points_around(cage, n, 0.1, 3);
  auto table = std::make_shared<BindTable>(test::bind_cage(cage, skin));
  const Deformer d(table, test::surface_of(*table));
  std::vector<float> posed = cage.positions, out(skin.size());
  for (size_t k = 0; k < posed.size(); k += 3) posed[k + 2] += 0.1f * posed[k];
  for (OffsetSource source : {OffsetSource::Bind, OffsetSource::Input}) {
    DeformInputs in;
    in.cage_positions = posed;
    in.skin_positions = skin;
    in.offsets = source;
    d.deform(in, out);  // warm-up (TBB's own first-use state)
    g_bytes = 0;
    g_counting = true;
    d.deform(in, out);
    g_counting = false;
    // The per-pose state (proportional to the cage: 65 KB for these 192 faces) is kept from the
    // warm-up and reused, so a frame allocates next to nothing; 4 KB leaves room for TBB's own
    // bookkeeping and is 200 times less than a float per skin vertex.
    EXPECT_LT(g_bytes.load(), 4096u) << (source == OffsetSource::Bind ? "bind" : "input");
  }
}

}  // namespace
}  // namespace ptf
