// Picks the deform kernel for the CPU at hand (deform_kernel.h).
#include "deform_kernel.h"

#include <cstdlib>
#include <cstring>

namespace ptf::kernel {

const Kernel& kernel_for_this_cpu() {
  // PTF_KERNEL=baseline or x86-64-v3 caps the choice (tests compare the kernels; a user whose
  // CPU slows its clock for AVX-512 can stay on AVX2).
  const char* forced = std::getenv("PTF_KERNEL");
  if (forced != nullptr && std::strcmp(forced, "baseline") == 0) return baseline::kernel;
#if defined(PTF_HAVE_X86_64_V3_KERNEL)
  static const bool v3 = __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
  static const bool v4 = v3 && __builtin_cpu_supports("avx512f") &&
                         __builtin_cpu_supports("avx512vl") && __builtin_cpu_supports("avx512bw") &&
                         __builtin_cpu_supports("avx512dq");
  const bool cap_v3 = forced != nullptr && std::strcmp(forced, "x86-64-v3") == 0;
  if (v4 && !cap_v3) return x86_64_v4::kernel;
  if (v3) return x86_64_v3::kernel;
#endif
  return baseline::kernel;
}

}  // namespace ptf::kernel
