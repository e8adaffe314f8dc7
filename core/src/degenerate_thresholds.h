// Where derivatives stop defining a frame: the thresholds of every evaluation path (the scalar
// rules in scalar_rules.h and the SIMD kernel's copy of them in deform_kernel.inc). Constants
// only: the kernel is compiled for two ISAs and may include no header with inline code.
#pragma once

namespace ptf::rules {

/// |D|^2 at or below which a derivative counts as vanished.
constexpr float kMinLength2 = 1e-30f;
/// sin^2 of the angle between Du and Dv at or below which they define no plane (about 1e-5 rad:
/// float derivatives carry ~1e-7 relative rounding, so smaller angles are noise).
constexpr float kMinSin2 = 1e-10f;
/// The same at the rest pose, where a vertex's fallback rule is chosen once: 100x larger, so that
/// a rigid motion of the cage, which changes the angle only by rounding, never crosses kMinSin2.
constexpr float kRestMinSin2 = 1e-8f;
/// The largest conditioning of a frame a vertex takes from its own derivatives at rest (deformer
/// rules, deformer_scalar.cpp): float rounding of the patch (6e-8 relative) then turns the frame by
/// at most about 6e-5 rad, typically far less; worse conditioned sites take the next rule.
constexpr float kRestMaxConditioning = 1e3f;

}  // namespace ptf::rules
