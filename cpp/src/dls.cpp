#include "morphik/dls.hpp"

#include <Eigen/Cholesky>
#include <algorithm>
#include <cmath>

#include "morphik/kinematics.hpp"

namespace morphik {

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
    Vec6 e = pose_error(T, target);
    pos_err[step] = e.head<3>().norm();
    rot_err[step] = log3(T.R.transpose() * target.R).norm();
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
      Mat6 A = J * J.transpose();
      A.diagonal().array() += lam2 * scale + 1e-18;
      const Vec6 y = A.llt().solve(e);
      bool frozen = false;
      for (int i = 0; i < n; ++i) {
        dq[i] = 0.0;
        for (int r = 0; r < 6; ++r) dq[i] += J(r, i) * y(r);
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
