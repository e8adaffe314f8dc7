// Picks the deform kernel for the CPU at hand (deform_kernel.h).
#include "deform_kernel.h"

#include <cstdlib>
#include <cstring>

namespace ptf::kernel {

const Kernel& kernel_for_this_cpu() {
  // PTF_KERNEL=baseline forces the portable kernel (tests compare the two).
  const char* forced = std::getenv("PTF_KERNEL");
  if (forced != nullptr && std::strcmp(forced, "baseline") == 0) return baseline::kernel;
#if defined(PTF_HAVE_X86_64_V3_KERNEL)
  static const bool v3 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  if (v3) return x86_64_v3::kernel;
#endif
  return baseline::kernel;
}

}  // namespace ptf::kernel
