// Exact symmetries of a revolute chain's forward kinematics, applied at random to sampled configurations:
// whole turns (theta + 2 pi k within the limits) and the flip of three consecutive axes through one point with
// the middle one perpendicular to the others (a spherical wrist or shoulder): (a + pi, -b, c + pi) when the
// outer axes are parallel, (a + pi, pi - b, c + pi) when all three are perpendicular. Either map reaches the
// same tip pose; `morphik.symmetry` finds the triples and documents why a sampler wants them.
#pragma once
#include <cstdint>

namespace morphik {

struct Flip {
  int first;      // joints first, first + 1, first + 2
  bool parallel;  // outer axes parallel (middle angle negates) rather than perpendicular (pi - middle)
};

// For each of the K rows of theta (K*n, in place): each flip applied with probability 1/2 where the flipped
// angles fit the limits after whole turns, then each joint in `turn_cols` moved to a turn drawn uniformly
// among those within [lower, upper]. Row k draws from its own splitmix64 stream seeded by (seed, k).
void spread_symmetries(double* theta, long K, int n, const double* lower, const double* upper,
                       const int* turn_cols, int n_turn, const Flip* flips, int n_flip, std::uint64_t seed);

}  // namespace morphik
