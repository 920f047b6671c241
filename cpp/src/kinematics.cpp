#include "morphik/kinematics.hpp"

#include <cmath>

#include "morphik/parallel.hpp"

namespace morphik {


Mat3 axis_rotation(const Vec3& w, double q) {
  const double s = std::sin(q), c = std::cos(q), v = 1.0 - c;
  Mat3 R;
  R << c + w.x() * w.x() * v, w.x() * w.y() * v - w.z() * s, w.x() * w.z() * v + w.y() * s,
      w.y() * w.x() * v + w.z() * s, c + w.y() * w.y() * v, w.y() * w.z() * v - w.x() * s,
      w.z() * w.x() * v - w.y() * s, w.z() * w.y() * v + w.x() * s, c + w.z() * w.z() * v;
  return R;
}

// Accumulated transform of the joints before joint i: the world pose of the screw i is (R w_i, R p_i + t).
Pose fk(const ChainView& c, const double* q) {
  Pose T;
  for (int i = 0; i < c.n; ++i) advance(T, c.axis(i), c.point(i), q[i]);
  Pose out;
  out.R = T.R * c.tool_rotation();
  out.t = T.R * c.tool_position() + T.t;
  return out;
}

Pose fk_jacobian(const ChainView& c, const double* q, double* J) {
  Pose T;
  Vec3 ws[kMaxJoints], ps[kMaxJoints];
  for (int i = 0; i < c.n; ++i) {
    const Vec3 w = c.axis(i), p = c.point(i);
    ws[i] = T.R * w;
    ps[i] = T.R * p + T.t;
    advance(T, w, p, q[i]);
  }
  Pose out;
  out.R = T.R * c.tool_rotation();
  out.t = T.R * c.tool_position() + T.t;
  const int n = c.n;
  for (int i = 0; i < n; ++i) {
    const Vec3 v = ws[i].cross(out.t - ps[i]);
    J[0 * n + i] = v.x();
    J[1 * n + i] = v.y();
    J[2 * n + i] = v.z();
    J[3 * n + i] = ws[i].x();
    J[4 * n + i] = ws[i].y();
    J[5 * n + i] = ws[i].z();
  }
  return out;
}

void link_points(const ChainView& c, const double* q, double* out) {
  Pose T;
  for (int i = 0; i < c.n; ++i) {
    const Vec3 w = c.axis(i), p = c.point(i);
    const Vec3 moved = T.R * p + T.t;
    out[3 * i] = moved.x();
    out[3 * i + 1] = moved.y();
    out[3 * i + 2] = moved.z();
    advance(T, w, p, q[i]);
  }
  const Vec3 tool = T.R * c.tool_position() + T.t;
  out[3 * c.n] = tool.x();
  out[3 * c.n + 1] = tool.y();
  out[3 * c.n + 2] = tool.z();
}

Vec3 log3(const Mat3& R) {
  const double tr = R.trace();
  const double cos_theta = std::max(-1.0, std::min(1.0, 0.5 * (tr - 1.0)));
  const Vec3 s(R(2, 1) - R(1, 2), R(0, 2) - R(2, 0), R(1, 0) - R(0, 1));
  const double sin_theta = 0.5 * s.norm();
  const double theta = std::atan2(sin_theta, cos_theta);
  if (theta < 1e-6) return 0.5 * (1.0 + theta * theta / 6.0) * s;  // theta / (2 sin theta) ~ 1/2 (1 + theta^2/6)
  if (kPi - theta > 1e-4) return (theta / (2.0 * sin_theta)) * s;
  // Near pi: the axis from the symmetric part, R + R^T = 2 cos I + 2 (1 - cos) a a^T; sign from s.
  const Mat3 B = 0.5 * (R + R.transpose()) - cos_theta * Mat3::Identity();
  int k = 0;
  B.diagonal().maxCoeff(&k);
  Vec3 a = B.col(k) / std::sqrt(std::max(B(k, k), 1e-300));
  a.normalize();
  if (a.dot(s) < 0) a = -a;
  return theta * a;
}

Vec6 pose_error(const Pose& current, const Pose& target, Vec3* log) {
  const Vec3 w = log3(current.R.transpose() * target.R);
  if (log) *log = w;
  Vec6 e;
  e.head<3>() = target.t - current.t;
  e.tail<3>() = current.R * w;
  return e;
}

PoseDefect pose_defect(const double* T, double rot_tol, double bottom_tol) {
  for (int i = 0; i < 16; ++i)
    if (!std::isfinite(T[i])) return kPoseNotFinite;
  const double bottom[4] = {0.0, 0.0, 0.0, 1.0};
  for (int i = 0; i < 4; ++i)
    if (std::abs(T[12 + i] - bottom[i]) > bottom_tol) return kPoseBottomRow;
  Mat3 R;
  for (int r = 0; r < 3; ++r)
    for (int c = 0; c < 3; ++c) R(r, c) = T[4 * r + c];
  const double ortho = (R * R.transpose() - Mat3::Identity()).cwiseAbs().maxCoeff();
  if (!(ortho <= rot_tol) || !(std::abs(R.determinant() - 1.0) <= rot_tol)) return kPoseNotRotation;
  return kPoseOk;
}

}  // namespace morphik
