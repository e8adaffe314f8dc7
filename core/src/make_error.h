// ptf::Error with a message assembled from parts (internal, not installed): strings as they are,
// numbers as std::to_string writes them, so a message reads the same wherever it is built.
//
//   throw make_error(ErrorCode::Parse, path, ":", line, ": '", text, "' is not a number");
#pragma once

#include <string>
#include <type_traits>

#include "ptframes/error.h"

namespace ptf {
namespace detail {

inline void append_part(std::string& out, const std::string& s) {
  out += s;
}
inline void append_part(std::string& out, const char* s) {
  out += s;
}
inline void append_part(std::string& out, char c) {
  out += c;
}
template <typename Number, typename = std::enable_if_t<std::is_arithmetic_v<Number>>>
void append_part(std::string& out, Number x) {
  out += std::to_string(x);
}

}  // namespace detail

/// The error `code` with the parts of its message concatenated.
template <typename... Parts>
Error make_error(ErrorCode code, const Parts&... parts) {
  std::string message;
  (detail::append_part(message, parts), ...);
  return Error(code, message);
}

}  // namespace ptf
