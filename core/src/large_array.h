// Storage for the large arrays a binding's runtime cache keeps (internal, not installed): an
// allocator that leaves elements uninitialised and backs arrays of 2 MiB or more with transparent
// huge pages where the kernel offers them.
//
// Why: a Deformer's arrays (a few hundred bytes per skin vertex) are written once at its build
// and streamed every pose. Each fresh 4 KiB page costs a fault on first touch, far more than the
// writes that fill it: on the VMs the figures come from about 8.6 us per page, 1,200 to 1,700
// faults in a Deformer build for a 40k skin, half of its time. A 2 MiB page faults once for 512
// of them, and every pose then walks 512 times fewer TLB entries.
#pragma once

#include <cstddef>
#include <cstdlib>
#include <memory>
#include <new>
#include <utility>
#include <vector>

#if defined(__linux__)
#include <sys/mman.h>
#endif

namespace ptf {

/// The size of a transparent huge page on x86-64 and the arrays that get them.
constexpr std::size_t kHugePageBytes = std::size_t(2) << 20;

/// Memory for `bytes` (>= kHugePageBytes), 2 MiB aligned, its whole 2 MiB pages advised to be
/// huge pages (advice the kernel may ignore: THP "never", other systems); the part after the last
/// whole one stays on small pages, so no array holds more than it uses (a huge page is backed in
/// full at its first touch: a 2.1 MiB array on two of them would waste 1.9 MiB).
/// Throws std::bad_alloc.
inline void* allocate_huge(std::size_t bytes) {
  const std::size_t rounded = (bytes + kHugePageBytes - 1) / kHugePageBytes * kHugePageBytes;
  void* p = std::aligned_alloc(kHugePageBytes, rounded);
  if (!p) throw std::bad_alloc();
#if defined(__linux__) && defined(MADV_HUGEPAGE)
  // Before the first touch: pages already faulted in stay small. A failure only means small pages.
  (void)madvise(p, bytes / kHugePageBytes * kHugePageBytes, MADV_HUGEPAGE);
#endif
  return p;
}

/// An allocator that leaves resized elements default-initialised (floats unset) instead of zeroed:
/// for arrays the build fills completely in parallel (zeroing them first wrote every page once in
/// a serial loop). Allocations of kHugePageBytes or more come from allocate_huge.
template <class T>
struct LargeArrayAllocator : std::allocator<T> {
  using value_type = T;
  template <class U>
  struct rebind {
    using other = LargeArrayAllocator<U>;
  };
  LargeArrayAllocator() = default;
  template <class U>
  LargeArrayAllocator(const LargeArrayAllocator<U>&) noexcept {}

  T* allocate(std::size_t n) {
    if (n > std::size_t(-1) / sizeof(T)) throw std::bad_alloc();
    if (n * sizeof(T) >= kHugePageBytes) return static_cast<T*>(allocate_huge(n * sizeof(T)));
    return std::allocator<T>::allocate(n);
  }
  void deallocate(T* p, std::size_t n) noexcept {
    if (n * sizeof(T) >= kHugePageBytes)
      std::free(p);
    else
      std::allocator<T>::deallocate(p, n);
  }
  template <class U>
  void construct(U* p) noexcept {
    ::new (static_cast<void*>(p)) U;
  }
  template <class U, class... A>
  void construct(U* p, A&&... a) {
    ::new (static_cast<void*>(p)) U(std::forward<A>(a)...);
  }
  template <class U>
  bool operator==(const LargeArrayAllocator<U>&) const noexcept {
    return true;
  }
  template <class U>
  bool operator!=(const LargeArrayAllocator<U>&) const noexcept {
    return false;
  }
};

/// A vector of a runtime cache's large arrays (LargeArrayAllocator).
template <class T>
using LargeVector = std::vector<T, LargeArrayAllocator<T>>;

}  // namespace ptf
