#include "ptframes/frame.h"

#include <cmath>
#include <cstring>
#include <string>

#include "make_error.h"
#include "ptframes/error.h"
#include "ptframes/limit_surface.h"
#include "scalar_rules.h"
#include "vec.h"

namespace ptf {

using detail::cross3;
using detail::length3;

FrameType parse_frame_type(const char* name) {
  const std::string s = name ? name : "";
  if (s == "poly" || s == "POLY") return FrameType::Poly;
  if (s == "limit" || s == "LIMIT") return FrameType::Limit;
  if (s == "poly-translation" || s == "POLY_TRANSLATION" || s == "poly_translation")
    return FrameType::PolyTranslation;
  throw make_error(ErrorCode::Parse, "unknown frame type '", s,
                   "' (expected poly, limit or poly-translation)");
}

const char* frame_type_name(FrameType type) {
  switch (type) {
    case FrameType::Poly:
      return "poly";
    case FrameType::Limit:
      return "limit";
    case FrameType::PolyTranslation:
      return "poly-translation";
  }
  return "poly-translation";
}

bool rotation_from_derivatives(const double Du[3], const double Dv[3], double R[3][3]) {
  return rules::rotation_from_derivatives(Du, Dv, R);
}

Frame limit_frame(const SurfaceSample& s, const Frame& fallback) {
  Frame f;
  std::memcpy(f.origin, s.P, sizeof f.origin);
  if (!rotation_from_derivatives(s.Du, s.Dv, f.R)) std::memcpy(f.R, fallback.R, sizeof f.R);
  return f;
}

Frame limit_frame_at(const LimitSurface& surface, const double* cp, const SurfaceLocation& at,
                     const Frame& fallback) {
  SurfaceSample s;
  surface.evaluate(cp, at, s);
  Frame f;
  std::memcpy(f.origin, s.P, sizeof f.origin);
  if (rotation_from_derivatives(s.Du, s.Dv, f.R)) return f;
  for (double towards_centre : {1e-4, 1e-2}) {
    SurfaceLocation near = at;
    near.u += (0.5 - at.u) * towards_centre;
    near.v += (0.5 - at.v) * towards_centre;
    SurfaceSample n;
    surface.evaluate(cp, near, n);
    if (rotation_from_derivatives(n.Du, n.Dv, f.R)) return f;
  }
  std::memcpy(f.R, fallback.R, sizeof f.R);
  return f;
}

bool cage_frame(const SurfaceSample& s, const double q[4][3], const double fallback_R[3][3],
                Frame& out) {
  std::memcpy(out.origin, s.P, sizeof out.origin);
  if (rotation_from_derivatives(s.Du, s.Dv, out.R)) return true;
  // Degenerate bilinear derivatives (a sub-quad folded or pinched at this point): use the
  // sub-quad's Newell normal with its longest edge as the tangent.
  double N[3] = {0, 0, 0};
  for (int k = 0; k < 4; ++k) {
    const double* a = q[k];
    const double* b = q[(k + 1) % 4];
    N[0] += (a[1] - b[1]) * (a[2] + b[2]);
    N[1] += (a[2] - b[2]) * (a[0] + b[0]);
    N[2] += (a[0] - b[0]) * (a[1] + b[1]);
  }
  double best[3] = {0, 0, 0};
  double best_len = 0;
  for (int k = 0; k < 4; ++k) {
    double e[3];
    detail::sub3(q[(k + 1) % 4], q[k], e);
    const double l = length3(e);
    if (l > best_len) {
      best_len = l;
      std::memcpy(best, e, sizeof best);
    }
  }
  // Build Du, Dv that span the plane of N with Du along the longest edge. N is normalized first:
  // its length is an area, so N x best would be cubic in the face's size and fall under the
  // derivative-length threshold on small faces whose plane is perfectly defined.
  const double ln = length3(N);
  if (!(ln > 0) || !std::isfinite(ln)) {
    std::memcpy(out.R, fallback_R, sizeof out.R);
    return false;
  }
  for (double& x : N) x /= ln;
  double Dv[3];
  cross3(N, best, Dv);
  if (rotation_from_derivatives(best, Dv, out.R)) return true;
  std::memcpy(out.R, fallback_R, sizeof out.R);
  return false;
}

}  // namespace ptf
