// Writing a file through a temporary sibling renamed over the target (not installed): a failed or
// interrupted write never leaves a partial file at the target path.
#pragma once

#include <functional>
#include <ostream>
#include <string>

namespace ptf::detail {

/// Calls `write` with a stream on a temporary file next to `path`, then renames it to `path`.
/// Throws ptf::Error(Io) naming the path on any failure; the temporary is removed.
void write_file_atomically(const std::string& path,
                           const std::function<void(std::ostream&)>& write);

}  // namespace ptf::detail
