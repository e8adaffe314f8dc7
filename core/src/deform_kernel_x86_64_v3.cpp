// The deform kernel for x86-64-v3 (AVX2, FMA): this file alone is compiled with -mavx2 -mfma
// (core/sources.cmake) and only runs where the CPU has both (kernel_for_this_cpu).
#define PTF_KERNEL_NS x86_64_v3
#define PTF_KERNEL_ISA "x86-64-v3"
#include "deform_kernel.inc"
