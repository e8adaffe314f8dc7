// ptframes — errors reported by every entry point of the core.
//
// Contract: the core never crashes, hangs or writes NaN on bad input; it throws ptf::Error with a
// code naming the class of problem and a message naming the instance ("affector vertices changed
// from 8 to 9"). Callers at a C boundary (the Blender modifier, the CLI) catch ptf::Error and
// std::bad_alloc.
#pragma once

#include <stdexcept>
#include <string>

namespace ptf {

enum class ErrorCode {
  EmptyMesh,           ///< a cage with no vertices/faces, or a skin with no vertices
  InvalidFace,         ///< a face with < 3 vertices, an index out of range, or a repeated index
  NonFinite,           ///< NaN or Inf in positions, weights or options
  DegenerateGeometry,  ///< zero-area face, all vertices coincident
  NonManifold,  ///< an edge shared by more than two faces, inconsistent winding, bow-tie vertex
  TopologyMismatch,   ///< the cage now differs from the bound cage (vertex/face count, face lists)
  SizeMismatch,       ///< an array of the wrong length (skin vertices, weights)
  OutOfRange,         ///< a value outside its documented range (weights outside [0,1], options)
  BindDataTruncated,  ///< serialized bind data ends early
  BindDataCorrupt,    ///< bad magic, checksum mismatch, inconsistent sizes
  BindDataVersion,    ///< serialized by a newer (or unknown) format version
  Io,                 ///< a file could not be read or written
  Parse,              ///< a text input (OBJ tags, weight file, CLI argument) is malformed
  Cancelled,          ///< the progress callback asked to stop
  ResourceLimit,      ///< an allocation the input asks for is impossible
};

/// Human-readable name of a code ("non-manifold", "bind data truncated", ...).
const char* error_code_name(ErrorCode code);

class Error : public std::runtime_error {
 public:
  Error(ErrorCode code, const std::string& message) : std::runtime_error(message), code_(code) {}
  ErrorCode code() const noexcept { return code_; }

 private:
  ErrorCode code_;
};

}  // namespace ptf
