// Capsule self-collision of one chain: capsules along the links between consecutive link points.
#pragma once
#include "morphik/types.hpp"

namespace morphik {

// Distance between segments [a0,a1] and [b0,b1] (robust for degenerate segments).
double segment_distance(const Vec3& a0, const Vec3& a1, const Vec3& b0, const Vec3& b1);

// Minimum surface distance over the checked capsule pairs at configuration q (+inf when none).
// Capsule k runs from link point k to k+1 with radius radii[k]. Links shorter than kLengthTol times the
// chain length are dropped (their neighbours' end caps cover them); two kept capsules are not checked
// when they are consecutive, or when the links between them are shorter in total than the sum of their
// radii (they touch at every configuration, as at any real joint).
double self_collision_distance(const ChainView& c, const double* q, const double* radii);

}  // namespace morphik
