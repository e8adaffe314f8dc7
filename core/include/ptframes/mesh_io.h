// ptframes — file I/O used by the `ptf` tool and tests: OBJ meshes (read with OpenMesh's reader),
// OpenSubdiv shape-file crease tags, and weight files.
#pragma once

#include <optional>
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

/// Reads an OBJ file (vertices and faces; normals, UVs and materials are ignored). Faces are kept
/// exactly as listed, a repeated vertex included. Throws ptf::Error (Io, Parse) naming the file
/// and line: a face of fewer than three corners, a vertex index out of range.
PolyMesh read_obj(const std::string& path);

/// Subdivision rules that override a cage file's tags (unset: the file's, else the default).
struct CageRules {
  std::optional<BoundaryInterpolation> boundary;
  std::optional<CreaseMethod> crease_method;
  std::optional<TriangleSubdivision> triangles;
};

/// Reads an OBJ cage with every tag of OpenSubdiv's shape files, as OpenSubdiv's regression suite
/// reads them (0-based indices):
///   `t crease 2k/1/0 A B ... S` or `2k/k/0` (edges, sharpness), `t corner n/1/0 V ... S` (or n
///   sharpness values), `t hole n/0/0 F ...` (faces without surface), `t interpolateboundary
///   1/0/0 N` (0 none, 1 edge and corner, 2 edge only), `t creasemethod 0/0/1 normal|chaikin`,
///   `t smoothtriangles 0/0/1 catmark|smooth`;
///   face-varying tags (`facevaryinginterpolateboundary`, `facevaryingpropagatecorners`) do not
///   change positions and are ignored; hierarchical edits (`vertexedit`, `edgeedit`, `faceedit`),
///   which OpenSubdiv 3 ignores too, are ignored with one warning line on stderr per tag name.
/// `rules` override the tags. The cage is validated (validate_cage). Throws ptf::Error (Io, Parse,
/// and validate_cage's).
Cage read_obj_cage(const std::string& path, const CageRules& rules = {});

/// Writes an OBJ (full float precision) through a temporary file renamed over `path`.
void write_obj(const std::string& path, const PolyMesh& mesh);

/// Reads a weight file: one number in [0,1] per line (blank lines and '#' comments ignored).
/// Throws ptf::Error (Io, Parse, OutOfRange, SizeMismatch when expected_count differs).
std::vector<float> read_weights(const std::string& path, size_t expected_count);

}  // namespace ptf
