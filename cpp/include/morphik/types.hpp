// Shared types of the morphik core: a non-owning view of one chain, poses, tolerances.
#pragma once
#include <Eigen/Core>
#include <Eigen/Geometry>

namespace morphik {

using Vec3 = Eigen::Vector3d;
using Mat3 = Eigen::Matrix3d;
using Vec6 = Eigen::Matrix<double, 6, 1>;
using Mat6 = Eigen::Matrix<double, 6, 6>;

constexpr double kPi = 3.14159265358979323846;
constexpr double kTwoPi = 2 * kPi;  // exact: doubling a double only moves its exponent

constexpr int kMaxJoints = 32;  // hard upper bound on joints per chain (stack buffers)

// One chain of n revolute joints, viewed in row-major buffers: w (n,3) unit directions, p (n,3) axis
// points, M (4,4) home tool pose, all in one base frame.
struct ChainView {
  int n;
  const double* w;
  const double* p;
  const double* M;
  Vec3 axis(int i) const { return Vec3(w[3 * i], w[3 * i + 1], w[3 * i + 2]); }
  Vec3 point(int i) const { return Vec3(p[3 * i], p[3 * i + 1], p[3 * i + 2]); }
  Mat3 tool_rotation() const {
    Mat3 R;
    for (int r = 0; r < 3; ++r)
      for (int c = 0; c < 3; ++c) R(r, c) = M[4 * r + c];
    return R;
  }
  Vec3 tool_position() const { return Vec3(M[3], M[7], M[11]); }
};

struct Pose {
  Mat3 R = Mat3::Identity();
  Vec3 t = Vec3::Zero();
};

// Read / write a row-major 4x4 homogeneous matrix.
inline Pose pose_from(const double* T) {
  Pose P;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) P.R(r, c) = T[4 * r + c];
    P.t(r) = T[4 * r + 3];
  }
  return P;
}
inline void pose_to(const Pose& P, double* T) {
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) T[4 * r + c] = P.R(r, c);
    T[4 * r + 3] = P.t(r);
  }
  T[12] = T[13] = T[14] = 0.0;
  T[15] = 1.0;
}

}  // namespace morphik
