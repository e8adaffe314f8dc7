// ptframes — a minimal non-owning view of a contiguous array (C++17 has no std::span).
#pragma once

#include <cstddef>
#include <vector>

namespace ptf {

template <class T>
struct Span {
  T* data = nullptr;
  size_t size = 0;

  Span() = default;
  Span(T* d, size_t n) : data(d), size(n) {}
  template <class U>
  Span(const std::vector<U>& v) : data(v.data()), size(v.size()) {}  // NOLINT: implicit by design
  template <class U>
  Span(std::vector<U>& v) : data(v.data()), size(v.size()) {}  // NOLINT
  bool empty() const { return size == 0; }
  T& operator[](size_t i) const { return data[i]; }
};

}  // namespace ptf
