// The deform kernel for x86-64-v4 (AVX-512 F, VL, BW, DQ on top of AVX2 and FMA): this file alone
// is compiled with those flags (core/sources.cmake) and only runs where the CPU has them all
// (kernel_for_this_cpu). It runs two groups on one regular patch as one sixteen-lane pair
// (PTF_KERNEL_PAIRS, deform_kernel.inc); every other group as the x86-64-v3 kernel does.
#define PTF_KERNEL_NS x86_64_v4
#define PTF_KERNEL_ISA "x86-64-v4"
#define PTF_KERNEL_PAIRS 1
#include "deform_kernel.inc"
