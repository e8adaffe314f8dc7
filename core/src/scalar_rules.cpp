#include "scalar_rules.h"

#include <tbb/blocked_range.h>
#include <tbb/parallel_reduce.h>

#include "make_error.h"

namespace ptf::rules {

void check_unit_weights(Span<const float> w, size_t n, const char* what) {
  if (w.empty()) return;
  if (w.size != n)
    throw make_error(ErrorCode::SizeMismatch, w.size, " ", what, "s for ", n, " skin vertices");
  // A branch-free (vectorised, parallel) pass first: a deform checks its weights every frame.
  const bool all_ok = tbb::parallel_reduce(
      tbb::blocked_range<size_t>(0, n, 1 << 16), true,
      [&](const tbb::blocked_range<size_t>& r, bool ok) {
        for (size_t i = r.begin(); i < r.end(); ++i) ok &= is_unit_weight(w[i]);
        return ok;
      },
      [](bool a, bool b) { return a && b; });
  if (all_ok) return;
  for (size_t i = 0; i < n; ++i)
    if (!is_unit_weight(w[i]))
      throw make_error(ErrorCode::OutOfRange, what, " of skin vertex ", i, " is outside [0, 1]");
}

}  // namespace ptf::rules
