// ptframes — file I/O used by the `ptf` tool and tests: OBJ meshes (read with OpenMesh's reader),
// OpenSubdiv shape-file crease tags, and weight files.
#pragma once

#include <string>
#include <vector>

#include "ptframes/cage.h"

namespace ptf {

/// A polygon mesh as read from a file: vertex order and faces exactly as in the file.
struct PolyMesh {
  std::vector<float> positions;    ///< #V*3
  std::vector<int> face_sizes;     ///< #F
  std::vector<int> face_vertices;  ///< sum(face_sizes), 0-based
  size_t vertex_count() const { return positions.size() / 3; }
};

/// Reads an OBJ file (vertices and faces; normals, UVs and materials are ignored). Throws
/// ptf::Error (Io, Parse) — also when the reader had to drop a face (fewer than three distinct
/// vertices).
PolyMesh read_obj(const std::string& path);

/// Reads an OBJ cage with OpenSubdiv shape-file tags: `t crease 2/1/0 A B S` (edge A-B, 0-based,
/// sharpness S) and `t corner 1/1/0 V S`. The cage is validated (validate_cage).
Cage read_obj_cage(const std::string& path,
                   BoundaryInterpolation boundary = BoundaryInterpolation::EdgeOnly);

/// Writes an OBJ (full float precision) through a temporary file renamed over `path`.
void write_obj(const std::string& path, const PolyMesh& mesh);

/// Reads a weight file: one number in [0,1] per line (blank lines and '#' comments ignored).
/// Throws ptf::Error (Io, Parse, OutOfRange, SizeMismatch when expected_count differs).
std::vector<float> read_weights(const std::string& path, size_t expected_count);

}  // namespace ptf
