// Exact symmetries of a revolute chain's forward kinematics, applied at random to sampled configurations:
// whole turns (theta + 2 pi k within the limits) and the flip of three consecutive axes through one point with
// the middle one perpendicular to the others (a spherical wrist or shoulder): (a + pi, m - b, c + pi), where m is
// twice the middle angle that turns the third axis onto the first (0 when the outer axes are parallel at the zero
// configuration, pi when all three are perpendicular). Either map reaches the same tip pose;
// `morphik.robot.symmetry` reads the triples from here (`_core.flip_triples`) and documents why a sampler wants them.
#pragma once
#include <cstdint>
#include <vector>

#include "morphik/chain.hpp"

namespace morphik {

struct Flip {
  int first;      // joints first, first + 1, first + 2
  double mirror;  // the flipped middle angle is mirror - b
};

// Whether the lines p_k + t w_k (k < 3; w and p 9 values each, unit w) pass through one point within tol: the
// least-squares point's distance to each line (three parallel lines meet only where they coincide). The one test
// of meeting axes: the flips here and the dataset table's Pieper flag (`morphik.robots.metrics`).
bool lines_meet(const double* w, const double* p, double tol);

// Every triple of consecutive axes of `c` (at its zero configuration) through one point within tol (in c's
// length unit) with the middle axis perpendicular to the other two, overlapping ones included.
std::vector<Flip> flip_triples(const Chain& c, double tol = 1e-9);

// For each of the K rows of theta (K*n, in place): each flip applied with probability 1/2 where the flipped
// angles fit the limits after whole turns, then each joint in `turn_cols` moved to a turn drawn uniformly
// among those within [lower, upper]. Row k draws from its own splitmix64 stream seeded by (seed, k).
void spread_symmetries(double* theta, long K, int n, const double* lower, const double* upper,
                       const int* turn_cols, int n_turn, const Flip* flips, int n_flip, std::uint64_t seed);

}  // namespace morphik
