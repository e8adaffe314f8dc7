// ptframes — frames on the affector and the memo's frame types.
//
// A frame is a rotation (orthonormal, right-handed: columns tangent, bitangent, normal) and an
// origin. The limit frame comes from the limit surface's derivatives, the cage frame from the
// cage's bilinear ptex sub-quad at the same parameters. A frame type mixes the two per vertex with
// two weights: t (translation) and r (rotation), 0 = limit, 1 = cage.
#pragma once

namespace ptf {

struct SurfaceSample;
struct SurfaceLocation;
class LimitSurface;

/// The memo's three frame types (DreamWorks TM 2013-001, sections 3-5).
enum class FrameType {
  Poly,             ///< rotation and translation from the cage (memo section 3): (t, r) = (1, 1)
  Limit,            ///< rotation and translation from the limit surface (section 4): (0, 0)
  PolyTranslation,  ///< rotation from the limit, translation from the cage (section 5): (1, 0)
};

/// Per-vertex mixing weights, each in [0,1]: 0 takes the limit surface, 1 the cage.
struct FrameWeights {
  float translation = 1.0f;  ///< t: origin = lerp(limit point, cage point, t)
  float rotation = 0.0f;     ///< r: rotation = nlerp(limit rotation, cage rotation, r)
};

/// The weights a frame type stands for.
constexpr FrameWeights frame_type_weights(FrameType type) {
  switch (type) {
    case FrameType::Poly:
      return {1.0f, 1.0f};
    case FrameType::Limit:
      return {0.0f, 0.0f};
    case FrameType::PolyTranslation:
      return {1.0f, 0.0f};
  }
  return {1.0f, 0.0f};
}

/// Parses "poly", "limit", "poly-translation" (also "POLY", "LIMIT", "POLY_TRANSLATION").
/// Throws ptf::Error(Parse) naming the accepted values.
FrameType parse_frame_type(const char* name);
const char* frame_type_name(FrameType type);

struct Frame {
  double R[3][3];    ///< rotation, R[row][col]; columns are tangent, bitangent, normal
  double origin[3];  ///< translation
};

/// Builds a right-handed orthonormal rotation from surface derivatives: N = normalize(Du x Dv),
/// tangent = normalize(Du) (orthogonal to N), bitangent = N x tangent.
/// Returns false (and leaves R untouched) when Du, Dv define no plane: |Du|^2 or |Dv|^2 at most
/// 1e-30, or sin^2 of their angle at most 1e-10 (the deformer's rule too); the caller then falls
/// back (see limit_frame).
bool rotation_from_derivatives(const double Du[3], const double Dv[3], double R[3][3]);

/// Limit frame from a limit sample. When the derivatives are degenerate (possible at extraordinary
/// vertices, infinitely sharp corners or on a collapsed cage) the rotation is taken from
/// `fallback` (typically the cage frame). Never produces NaN for finite input.
Frame limit_frame(const SurfaceSample& limit, const Frame& fallback);

/// Limit frame at a location with the fallbacks the memo's method needs at extraordinary vertices
/// and infinitely sharp corners, where the derivatives vanish or become parallel: the derivatives
/// at the location, else at points moved 1e-4 then 1e-2 of the way toward the ptex face centre,
/// else `fallback`'s rotation. Deterministic, never NaN for finite input.
///   control_points  from LimitSurface::compute_control_points
Frame limit_frame_at(const LimitSurface& surface, const double* control_points,
                     const SurfaceLocation& at, const Frame& fallback);

/// Cage frame from a cage sample and the ptex sub-quad corners; degenerate derivatives fall back
/// to the sub-quad's Newell normal, then to `fallback_R`. Returns false only when even the Newell
/// normal is undefined (a collapsed face), in which case R = fallback_R.
bool cage_frame(const SurfaceSample& cage, const double corners[4][3],
                const double fallback_R[3][3], Frame& out);

}  // namespace ptf
