#include "morphik/dls.hpp"

#include <algorithm>
#include <cmath>

#include "morphik/kinematics.hpp"

namespace morphik {

namespace {

// A = J J^T + d I for the 6 x n row-major J (the lower triangle; A is symmetric): 21 dot products of length n,
// without the general matrix product's dispatch for a 6 x n x 6 product.
inline void gram(const double* J, int n, double d, double (&A)[6][6]) {
  for (int r = 0; r < 6; ++r)
    for (int k = 0; k <= r; ++k) {
      double s = 0.0;
      for (int i = 0; i < n; ++i) s += J[r * n + i] * J[k * n + i];
      A[r][k] = s;
    }
  for (int r = 0; r < 6; ++r) A[r][r] += d;
}

// y = A^-1 e for the symmetric positive definite 6 x 6 A (its lower triangle), by Cholesky: A = L L^T, then the
// two triangular solves. The damping keeps A positive definite.
inline void cholesky_solve(double (&A)[6][6], const double* e, double* y) {
  for (int j = 0; j < 6; ++j) {
    double d = A[j][j];
    for (int k = 0; k < j; ++k) d -= A[j][k] * A[j][k];
    A[j][j] = std::sqrt(d);
    const double inv = 1.0 / A[j][j];
    for (int i = j + 1; i < 6; ++i) {
      double v = A[i][j];
      for (int k = 0; k < j; ++k) v -= A[i][k] * A[j][k];
      A[i][j] = v * inv;
    }
  }
  for (int i = 0; i < 6; ++i) {  // L z = e
    double v = e[i];
    for (int k = 0; k < i; ++k) v -= A[i][k] * y[k];
    y[i] = v / A[i][i];
  }
  for (int i = 5; i >= 0; --i) {  // L^T y = z
    double v = y[i];
    for (int k = i + 1; k < 6; ++k) v -= A[k][i] * y[k];
    y[i] = v / A[i][i];
  }
}

}  // namespace

bool dls_converged(const DLSOptions& opt, double ep, double eo) {
  if (!(opt.pos_tol > 0.0 || opt.rot_tol > 0.0)) return false;
  return (opt.pos_weight == 0.0 || ep < opt.pos_tol) && (opt.rot_weight == 0.0 || eo < opt.rot_tol);
}

int dls(const ChainView& c, const double* lower, const double* upper, double* q, const Pose& target,
        const DLSOptions& opt, double* pos_err, double* rot_err) {
  const int n = c.n;
  double Jbuf[6 * kMaxJoints];
  const double lam2 = opt.damping * opt.damping;
  bool inside = true;  // a start outside the limits is not accepted before one clamping step
  for (int i = 0; i < n; ++i) inside = inside && lower[i] <= q[i] && q[i] <= upper[i];
  for (int step = 0;; ++step) {
    const Pose T = fk_jacobian(c, q, Jbuf);
    Vec3 w;  // the rotation's log, once: its norm is the angle
    Vec6 e = pose_error(T, target, &w);
    pos_err[step] = e.head<3>().norm();
    rot_err[step] = w.norm();
    if (step == opt.steps || ((step > 0 || inside) && dls_converged(opt, pos_err[step], rot_err[step]))) {
      std::fill(pos_err + step + 1, pos_err + opt.steps + 1, pos_err[step]);
      std::fill(rot_err + step + 1, rot_err + opt.steps + 1, rot_err[step]);
      return step;
    }
    Eigen::Map<Eigen::Matrix<double, 6, Eigen::Dynamic, Eigen::RowMajor>> J(Jbuf, 6, n);
    J.topRows<3>() *= opt.pos_weight;
    J.bottomRows<3>() *= opt.rot_weight;
    e.head<3>() *= opt.pos_weight;
    e.tail<3>() *= opt.rot_weight;
    const double ratio = std::min(1.0, e.norm() / kAdaptiveRef);
    const double scale = !opt.adaptive ? 1.0 : opt.adaptive_power == 1.0 ? ratio : std::pow(ratio, opt.adaptive_power);
    double dq[kMaxJoints];
    for (int pass = 0; pass <= (opt.active_set ? n : 0); ++pass) {
      double A[6][6];
      gram(Jbuf, n, lam2 * scale + 1e-18, A);
      double y[6];
      cholesky_solve(A, e.data(), y);
      bool frozen = false;
      for (int i = 0; i < n; ++i) {
        dq[i] = 0.0;
        for (int r = 0; r < 6; ++r) dq[i] += J(r, i) * y[r];
        if (opt.active_set && ((q[i] <= lower[i] && dq[i] < 0.0) || (q[i] >= upper[i] && dq[i] > 0.0)) &&
            J.col(i).squaredNorm() > 0.0) {
          J.col(i).setZero();  // at its limit and pushed outwards: this step goes without it
          frozen = true;
        }
      }
      if (!frozen) break;
    }
    for (int i = 0; i < n; ++i) {
      // Clamped into [lower, upper] exactly (bitwise: min/max return one of their arguments).
      q[i] = std::min(upper[i], std::max(lower[i], q[i] + dq[i]));
    }
  }
}

}  // namespace morphik
