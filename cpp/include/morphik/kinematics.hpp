// Product-of-exponentials forward kinematics, Jacobians and link points of one chain.
#pragma once
#include "morphik/types.hpp"

namespace morphik {

// Rotation by angle q about the unit axis w (Rodrigues).
Mat3 axis_rotation(const Vec3& w, double q);

// T <- T * exp([S] q) for the screw through point p along unit axis w: the product-of-exponentials step.
inline void advance(Pose& T, const Vec3& w, const Vec3& p, double q) {
  const Mat3 Ri = axis_rotation(w, q);
  T.t += T.R * (p - Ri * p);
  T.R = T.R * Ri;
}

// Tool pose T(q) = exp([S_1] q_1) ... exp([S_n] q_n) M.
Pose fk(const ChainView& c, const double* q);

// Tool pose and the 6 x n Jacobian (rows v then omega; tool-point velocity and angular velocity, both in
// the base frame: Pinocchio's LOCAL_WORLD_ALIGNED). J is row-major with row stride n.
Pose fk_jacobian(const ChainView& c, const double* q, double* J);

// The n axis points moved by the joints before them, then the tool position: (n+1) x 3 row-major.
void link_points(const ChainView& c, const double* q, double* out);

// Rotation vector log(R) (angle in [0, pi]), robust near 0 and pi.
Vec3 log3(const Mat3& R);

// 6-D pose error [t* - t; R log3(R^T R*)] of `current` towards `target`, both in the base frame; where `log` is
// given, also log3(R^T R*) itself (its norm is the orientation error).
Vec6 pose_error(const Pose& current, const Pose& target, Vec3* log = nullptr);

// What is wrong with a row-major 4x4 matrix as a rigid transform: kPoseOk, kPoseNotFinite (NaN or inf),
// kPoseBottomRow (bottom row off [0, 0, 0, 1] by more than bottom_tol), kPoseNotRotation (an entry of
// |R R^T - I| or |det R - 1| above rot_tol), checked in that order.
enum PoseDefect : signed char { kPoseOk = 0, kPoseNotFinite = 1, kPoseBottomRow = 2, kPoseNotRotation = 3 };
PoseDefect pose_defect(const double* T, double rot_tol, double bottom_tol);

}  // namespace morphik
