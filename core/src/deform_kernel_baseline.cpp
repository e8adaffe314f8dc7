// The deform kernel for the baseline ISA of the build (SSE2 on x86-64).
#define PTF_KERNEL_NS baseline
#define PTF_KERNEL_ISA "baseline"
#include "deform_kernel.inc"
