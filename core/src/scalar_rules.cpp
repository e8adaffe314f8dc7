#include "scalar_rules.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include "make_error.h"

namespace ptf::rules {

void check_unit_weights(Span<const float> w, size_t n, const char* what) {
  if (w.empty()) return;
  if (w.size != n)
    throw make_error(ErrorCode::SizeMismatch, w.size, " ", what, "s for ", n, " skin vertices");
  // A branch-free (vectorised) pass first, in parallel for large skins: a deform checks its
  // weights every frame. Small ones stay on the calling thread (a task costs more than they do).
  constexpr size_t kGrain = size_t(1) << 16;
  const auto range_ok = [&](size_t begin, size_t end) {
    // Bitwise, not is_unit_weight's &&: a short-circuit keeps the compiler from vectorising.
    int ok = 1;
    for (size_t i = begin; i < end; ++i) ok &= int(w[i] >= 0.0f) & int(w[i] <= 1.0f);
    return ok != 0;
  };
  const bool all_ok = n <= kGrain ? range_ok(0, n)
                                  : tbb::parallel_reduce(
                                        tbb::blocked_range<size_t>(0, n, kGrain), true,
                                        [&](const tbb::blocked_range<size_t>& r, bool ok) {
                                          return ok && range_ok(r.begin(), r.end());
                                        },
                                        [](bool a, bool b) { return a && b; });
  if (all_ok) return;
  for (size_t i = 0; i < n; ++i)
    if (!is_unit_weight(w[i]))
      throw make_error(ErrorCode::OutOfRange, what, " of skin vertex ", i, " is outside [0, 1]");
}

}  // namespace ptf::rules
