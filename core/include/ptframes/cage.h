// ptframes — the affector cage: a polygon mesh whose Catmull-Clark limit surface drives the skin.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace ptf {

/// How the limit surface treats open boundaries (OpenSubdiv's
/// Sdc::Options::VtxBoundaryInterpolation; the `interpolateboundary` tag of its shape files).
enum class BoundaryInterpolation : uint8_t {
  EdgeOnly = 0,  ///< boundary edges are sharp, corners smooth: Blender's Subdivision Surface "All"
  EdgeAndCorner = 1,  ///< boundary edges sharp and valence-2 corners sharp: "Keep Corners"
  None = 2,  ///< OpenSubdiv's VTX_BOUNDARY_NONE: faces on a boundary have no limit surface (as
             ///< holes); never a default, only when a cage file asks for it
};

/// How semi-sharp creases decay with subdivision (Sdc::Options::CreasingMethod; the
/// `creasemethod` tag).
enum class CreaseMethod : uint8_t {
  Normal = 0,   ///< sharpness decreases by 1 per level (OpenSubdiv's CREASE_UNIFORM)
  Chaikin = 1,  ///< Chaikin's averaging of neighbouring sharpness (CREASE_CHAIKIN)
};

/// Catmull-Clark weights at triangles (Sdc::Options::TriangleSubdivision; the `smoothtriangles`
/// tag).
enum class TriangleSubdivision : uint8_t {
  Catmark = 0,  ///< the standard rule (TRI_SUB_CATMARK)
  Smooth = 1,   ///< Loop-like weights on triangles (TRI_SUB_SMOOTH)
};

/// A sharp edge between two cage vertices. Sharpness is OpenSubdiv's: 0 smooth, >= 10 infinitely
/// sharp; a Blender edge crease c in [0,1] is c*c*10.
struct EdgeSharpness {
  int v0 = 0;
  int v1 = 0;
  float sharpness = 0.0f;
  bool operator==(const EdgeSharpness& o) const {
    return v0 == o.v0 && v1 == o.v1 && sharpness == o.sharpness;
  }
};

/// A sharp (corner) vertex, same sharpness scale as EdgeSharpness.
struct VertexSharpness {
  int vertex = 0;
  float sharpness = 0.0f;
  bool operator==(const VertexSharpness& o) const {
    return vertex == o.vertex && sharpness == o.sharpness;
  }
};

/// Connectivity and sharpness of a cage; positions are separate so that a posed cage is just a new
/// positions buffer over the same topology.
struct CageTopology {
  int vertex_count = 0;                       ///< number of cage vertices
  std::vector<int> face_sizes;                ///< #F  vertex count of each face (>= 3)
  std::vector<int> face_vertices;             ///< sum(face_sizes) vertex indices, faces in order,
                                              ///<     counter-clockwise seen from outside
  std::vector<EdgeSharpness> edge_sharpness;  ///< optional creases (edges must exist in the faces)
  std::vector<VertexSharpness> vertex_sharpness;  ///< optional corners
  BoundaryInterpolation boundary = BoundaryInterpolation::EdgeOnly;
  CreaseMethod crease_method = CreaseMethod::Normal;
  TriangleSubdivision triangles = TriangleSubdivision::Catmark;
  std::vector<int> holes;  ///< faces with no limit surface (OpenSubdiv's `hole` tag), ascending

  int face_count() const { return static_cast<int>(face_sizes.size()); }
  /// The subdivision options beyond the faces and their sharpness are OpenSubdiv's defaults
  /// (edge-only boundaries, normal creases, Catmark triangles, no holes): what Blender's
  /// Subdivision Surface modifier uses.
  bool has_default_rules() const {
    return boundary == BoundaryInterpolation::EdgeOnly && crease_method == CreaseMethod::Normal &&
           triangles == TriangleSubdivision::Catmark && holes.empty();
  }
  bool operator==(const CageTopology& o) const {
    return vertex_count == o.vertex_count && face_sizes == o.face_sizes &&
           face_vertices == o.face_vertices && edge_sharpness == o.edge_sharpness &&
           vertex_sharpness == o.vertex_sharpness && boundary == o.boundary &&
           crease_method == o.crease_method && triangles == o.triangles && holes == o.holes;
  }
  bool operator!=(const CageTopology& o) const { return !(*this == o); }
};

/// A cage: topology plus positions.
struct Cage {
  CageTopology topology;
  std::vector<float> positions;  ///< #V by 3, xyz per vertex
};

/// Checks the topology alone: at least one face, sizes in [3, 65535], indices in [0,
/// vertex_count), no vertex in more than 65535 face corners (OpenSubdiv's valence limit),
/// sharpness tags finite, >= 0 and naming existing edges/vertices, holes naming existing faces in
/// ascending order, not every face a hole, enum values known. Non-manifold topology is valid, as
/// OpenSubdiv refines it: edges on three or more faces, bow-tie vertices, inconsistent winding,
/// faces back to back or repeating a vertex, vertices no face uses. Throws ptf::Error (EmptyMesh,
/// InvalidFace, OutOfRange).
void validate_topology(const CageTopology& topology);

/// Checks positions against a validated topology: #V*3 finite values, not all coincident, no face
/// of distinct vertices with zero area (relative to the cage's bounding-box diagonal; a face that
/// repeats a vertex may be degenerate by construction). Throws ptf::Error.
///   P  #V*3 positions
void validate_positions(const CageTopology& topology, const float* P, size_t count);

/// validate_topology + validate_positions.
void validate_cage(const Cage& cage);

/// Largest coordinate magnitude accepted anywhere (cage and skin positions): beyond it, products
/// in the frame math (squared lengths of cross products) would overflow single precision.
constexpr float kMaxCoordinate = 1e9f;

/// Checks that #P*3 coordinates are finite and within +-kMaxCoordinate; throws ptf::Error
/// (NonFinite, OutOfRange) naming the first bad point: "<what> vertex 3 has a non-finite
/// coordinate" / "... a coordinate beyond +-1e9".
///   what  "affector" or "skin", for the message
void validate_points(const float* P, size_t count, const char* what);

/// Bounding-box diagonal of #V points (0 for none).
double bounding_box_diagonal(const float* P, size_t vertex_count);

/// The vertices some face visits twice, not one after the other (a face pinched at a vertex, as
/// [6, 5, 0, 4, 5, 7] at 5), sorted. The limit surface makes them infinitely sharp corners: a
/// non-manifold vertex OpenSubdiv 3.5 mistook for a crease there crashed its Gregory patches
/// (found by fuzz_affector; later OpenSubdiv corrects that detection, which tags such vertices
/// sharp). Faces that repeat a vertex in a row (a zero-length edge) are not pinched.
///   topology  a topology whose faces index valid vertices (validate_topology)
std::vector<int> pinched_vertices(const CageTopology& topology);

}  // namespace ptf
