// The canonical form of a chain (MorphIK, "Canonical Robot Representation").
#pragma once
#include <vector>

#include "morphik/types.hpp"

namespace morphik {

// Tolerances of the canonical form, in units of the chain's total length (lengths) or unitless.
constexpr double kParallelTol = 1e-9;   // |w_a x w_b| below this: parallel axes
constexpr double kLengthTol = 1e-9;     // relative distances below this: zero-length link / point on axis
constexpr double kComponentTol = 1e-9;  // axis components below this are negligible for the sign rule
constexpr double kTieTol = 1e-9;        // parameter entries closer than this tie in the reversal tie-break

struct CanonicalResult {
  int n = 0;
  std::vector<double> w, p, lower, upper;  // (n,3), (n,3), (n,), (n,)
  double M[16];                            // canonical home tool pose
  double base[16];                         // T_orig = base * unscale(T_canon)
  std::vector<double> flips, offsets;      // q = flips * theta + offsets
  double scale = 1.0;                      // canonical length = scale * original length
};

// Canonicalise a chain with limits lower/upper (n,). Throws std::invalid_argument on a zero-length chain.
CanonicalResult canonicalize(const ChainView& c, const double* lower, const double* upper);

// Total length of the canonical path through the axis points (the first closest to the next non-parallel
// axis, each later one closest to the previous point) plus the tool segment, at the chain's zero.
double reach(const ChainView& c);

}  // namespace morphik
