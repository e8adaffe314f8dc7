// The shared numerical rules (core/src/scalar_rules.h) against closed forms, and the SIMD
// kernel's copy of the degenerate-derivative rule against them at the thresholds, both ISAs.
#include "scalar_rules.h"

#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "deform_kernel.h"
#include "ptframes/error.h"

namespace ptf {
namespace {

// The basis against the closed-form uniform cubic B-spline (and its derivatives), 1e-15; with a
// boundary folded in, the weights still sum to 1 (derivatives to 0) and reproduce a linear
// function: the phantom point 2 P0 - P1 keeps the curve on the line.
TEST(ScalarRules, BsplineBasisIsTheUniformCubicBspline) {
  for (double s = 0; s <= 1.0; s += 0.125) {
    double B[4], D[4], DD[4];
    rules::bspline_basis(s, false, false, B, D, DD);
    const double t = 1 - s;
    const double want_B[4] = {t * t * t / 6, (3 * s * s * s - 6 * s * s + 4) / 6,
                              (-3 * s * s * s + 3 * s * s + 3 * s + 1) / 6, s * s * s / 6};
    const double want_D[4] = {-t * t / 2, (3 * s * s - 4 * s) / 2, (-3 * s * s + 2 * s + 1) / 2,
                              s * s / 2};
    const double want_DD[4] = {t, 3 * s - 2, 1 - 3 * s, s};
    for (int k = 0; k < 4; ++k) {
      EXPECT_NEAR(B[k], want_B[k], 1e-15) << s;
      EXPECT_NEAR(D[k], want_D[k], 1e-15) << s;
      EXPECT_NEAR(DD[k], want_DD[k], 1e-15) << s;
    }
    for (bool lo : {false, true})
      for (bool hi : {false, true}) {
        rules::bspline_basis(s, lo, hi, B, D, DD);
        double sum_B = 0, sum_D = 0, lin_B = 0, lin_D = 0;
        for (int k = 0; k < 4; ++k) {
          sum_B += B[k], sum_D += D[k];
          lin_B += B[k] * (k - 1), lin_D += D[k] * (k - 1);  // the line x = k - 1
        }
        EXPECT_NEAR(sum_B, 1, 1e-15);
        EXPECT_NEAR(sum_D, 0, 1e-15);
        EXPECT_NEAR(lin_B, s, 1e-15) << lo << hi;
        EXPECT_NEAR(lin_D, 1, 1e-15) << lo << hi;
        if (lo) EXPECT_EQ(B[0], 0.0);
        if (hi) EXPECT_EQ(B[3], 0.0);
      }
  }
}

TEST(ScalarRules, BilinearInterpolatesTheCorners) {
  const double q[4][3] = {{0, 0, 0}, {2, 0, 1}, {2, 3, 0}, {0, 3, 2}};
  double C[3], Cu[3], Cv[3];
  for (int k = 0; k < 4; ++k) {
    const double u = (k == 1 || k == 2) ? 1 : 0, v = k >= 2 ? 1 : 0;
    rules::bilinear(q[0], q[1], q[2], q[3], u, v, C, Cu, Cv);
    for (int c = 0; c < 3; ++c) EXPECT_EQ(C[c], q[k][c]);
  }
  rules::bilinear(q[0], q[1], q[2], q[3], 0.25, 0.5, C, Cu, Cv);
  for (int c = 0; c < 3; ++c) {  // central differences of the bilinear map are exact
    double a[3], b[3];
    rules::bilinear(q[0], q[1], q[2], q[3], 0.25 + 1e-3, 0.5, a);
    rules::bilinear(q[0], q[1], q[2], q[3], 0.25 - 1e-3, 0.5, b);
    EXPECT_NEAR(Cu[c], (a[c] - b[c]) / 2e-3, 1e-12);
    rules::bilinear(q[0], q[1], q[2], q[3], 0.25, 0.5 + 1e-3, a);
    rules::bilinear(q[0], q[1], q[2], q[3], 0.25, 0.5 - 1e-3, b);
    EXPECT_NEAR(Cv[c], (a[c] - b[c]) / 2e-3, 1e-12);
  }
}

TEST(ScalarRules, BilinearFromOffsetsIsTheBilinearMap) {
  // A small sub-quad far from the origin, as the deformer's pose stores it: corner 0 and the
  // offsets of the others. Same map as rules::bilinear on the absolute corners.
  const double q[4][3] = {
      {100, -50, 20}, {100.002, -50, 20.001}, {100.002, -49.997, 20}, {100, -49.997, 20.002}};
  double d[4][3];
  for (int k = 0; k < 4; ++k)
    for (int c = 0; c < 3; ++c) d[k][c] = q[k][c] - q[0][c];
  for (double u : {0.0, 0.3, 1.0})
    for (double v : {0.0, 0.7, 1.0}) {
      double C[3], Cu[3], Cv[3], E[3], Eu[3], Ev[3];
      rules::bilinear(q[0], q[1], q[2], q[3], u, v, C, Cu, Cv);
      rules::bilinear_from_offsets(q[0], d[1], d[2], d[3], u, v, E, Eu, Ev);
      for (int c = 0; c < 3; ++c) {
        EXPECT_NEAR(E[c], C[c], 1e-12);
        EXPECT_NEAR(Eu[c], Cu[c], 1e-9);  // the absolute corners' own rounding, 1e-14 / 1e-3
        EXPECT_NEAR(Ev[c], Cv[c], 1e-9);
      }
    }
}

TEST(ScalarRules, RotationIsOrthonormalRightHandedAlongDu) {
  const double Du[3] = {2, 0.5, 0.1}, Dv[3] = {0.3, 1.5, -0.2};
  double R[3][3];
  ASSERT_TRUE(rules::rotation_from_derivatives(Du, Dv, R));
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) {
      double d = 0;
      for (int r = 0; r < 3; ++r) d += R[r][i] * R[r][j];
      EXPECT_NEAR(d, i == j ? 1 : 0, 1e-15);
    }
  const double det = R[0][0] * (R[1][1] * R[2][2] - R[1][2] * R[2][1]) -
                     R[0][1] * (R[1][0] * R[2][2] - R[1][2] * R[2][0]) +
                     R[0][2] * (R[1][0] * R[2][1] - R[1][1] * R[2][0]);
  EXPECT_NEAR(det, 1, 1e-15);
  const double lu = std::sqrt(Du[0] * Du[0] + Du[1] * Du[1] + Du[2] * Du[2]);
  for (int r = 0; r < 3; ++r) EXPECT_NEAR(R[r][0], Du[r] / lu, 1e-15);
}

/// Du of length su along x, Dv of length sv in the xy plane, at an angle whose sin^2 is `sin2`.
void derivatives_at(double sin2, float su, float sv, float Du[3], float Dv[3]) {
  const double s = std::sqrt(sin2), c = std::sqrt(1 - sin2);
  Du[0] = su, Du[1] = 0, Du[2] = 0;
  Dv[0] = float(c * sv), Dv[1] = float(s * sv), Dv[2] = 0;
}

// Both ISAs of the kernel take the same decision as the scalar rule a factor 1.1 on either side of
// each threshold: angles (sin^2 around kMinSin2) and lengths (|Du|^2 around kMinLength2, with a
// long Dv so that the cross product stays representable), and NaN.
TEST(ScalarRules, KernelDegenerateRuleMatchesTheScalarRule) {
  struct Case {
    double sin2;
    float su, sv;
    bool defined;
  };
  const double kSin2 = rules::kMinSin2;
  const float kLen = std::sqrt(rules::kMinLength2);
  const Case cases[kernel::kLanes] = {
      {kSin2 * 1.1, 1.0f, 1.0f, true},    {kSin2 / 1.1, 1.0f, 1.0f, false},
      {0.5, kLen * 1.1f, 1e15f, true},    {0.5, kLen / 1.1f, 1e15f, false},
      {kSin2 * 1.1, 1e3f, 1e2f, true},    {kSin2 / 1.1, 1e-3f, 1e-2f, false},
      {0.25, std::nanf(""), 1.0f, false}, {1.0, 1.0f, 1.0f, true},
  };
  float Du[3][kernel::kLanes], Dv[3][kernel::kLanes];
  uint32_t want = 0;
  for (int l = 0; l < kernel::kLanes; ++l) {
    float du[3], dv[3], R[3][3];
    derivatives_at(cases[l].sin2, cases[l].su, cases[l].sv, du, dv);
    for (int c = 0; c < 3; ++c) Du[c][l] = du[c], Dv[c][l] = dv[c];
    const bool scalar = rules::rotation_from_derivatives(du, dv, R);
    EXPECT_EQ(scalar, cases[l].defined) << "lane " << l;
    want |= uint32_t(scalar) << l;
  }
  EXPECT_EQ(kernel::baseline::kernel.planes(Du, Dv), want);
  if (std::string(kernel::kernel_for_this_cpu().isa) != "baseline")
    EXPECT_EQ(kernel::kernel_for_this_cpu().planes(Du, Dv), want)
        << kernel::kernel_for_this_cpu().isa;
}

TEST(ScalarRules, UnitWeightCheck) {
  const std::vector<float> ok = {0.0f, 0.5f, 1.0f};
  EXPECT_NO_THROW(rules::check_unit_weights(ok, 3, "rotation weight"));
  EXPECT_NO_THROW(rules::check_unit_weights({}, 3, "rotation weight"));
  try {
    rules::check_unit_weights(ok, 4, "rotation weight");
    ADD_FAILURE();
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), ErrorCode::SizeMismatch);
    EXPECT_STREQ(e.what(), "3 rotation weights for 4 skin vertices");
  }
  for (float bad : {-0.01f, 1.01f, std::nanf("")}) {
    const std::vector<float> w = {0.5f, bad};
    try {
      rules::check_unit_weights(w, 2, "influence");
      ADD_FAILURE() << bad;
    } catch (const Error& e) {
      EXPECT_EQ(e.code(), ErrorCode::OutOfRange);
      EXPECT_STREQ(e.what(), "influence of skin vertex 1 is outside [0, 1]");
    }
  }
}

}  // namespace
}  // namespace ptf
