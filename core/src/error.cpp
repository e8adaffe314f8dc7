#include "ptframes/error.h"

namespace ptf {

const char* error_code_name(ErrorCode code) {
  switch (code) {
    case ErrorCode::EmptyMesh:
      return "empty mesh";
    case ErrorCode::InvalidFace:
      return "invalid face";
    case ErrorCode::NonFinite:
      return "non-finite value";
    case ErrorCode::DegenerateGeometry:
      return "degenerate geometry";
    case ErrorCode::NonManifold:
      return "non-manifold";
    case ErrorCode::TopologyMismatch:
      return "topology mismatch";
    case ErrorCode::SizeMismatch:
      return "size mismatch";
    case ErrorCode::OutOfRange:
      return "out of range";
    case ErrorCode::BindDataTruncated:
      return "bind data truncated";
    case ErrorCode::BindDataCorrupt:
      return "bind data corrupt";
    case ErrorCode::BindDataVersion:
      return "bind data version";
    case ErrorCode::Io:
      return "i/o error";
    case ErrorCode::Parse:
      return "parse error";
    case ErrorCode::Cancelled:
      return "cancelled";
    case ErrorCode::ResourceLimit:
      return "resource limit";
  }
  return "error";
}

}  // namespace ptf
