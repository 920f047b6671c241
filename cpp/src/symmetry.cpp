#include "morphik/symmetry.hpp"
#include "morphik/random.hpp"
#include "morphik/types.hpp"

#include <Eigen/Dense>
#include <cmath>

namespace morphik {
namespace {

// The lowest of x + 2 pi k at or above lo (x itself where lo is not finite).
double lowest_turn(double x, double lo) { return std::isfinite(lo) ? x - kTwoPi * std::floor((x - lo) / kTwoPi) : x; }

}  // namespace

bool lines_meet(const double* w, const double* p, double tol) {
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero(), P[3];
  Eigen::Vector3d rhs = Eigen::Vector3d::Zero();
  for (int k = 0; k < 3; ++k) {
    const Eigen::Vector3d wk(w[3 * k], w[3 * k + 1], w[3 * k + 2]), pk(p[3 * k], p[3 * k + 1], p[3 * k + 2]);
    P[k] = Eigen::Matrix3d::Identity() - wk * wk.transpose();
    A += P[k];
    rhs += P[k] * pk;
  }
  const Eigen::Vector3d x = A.completeOrthogonalDecomposition().solve(rhs);
  for (int k = 0; k < 3; ++k) {
    const Eigen::Vector3d pk(p[3 * k], p[3 * k + 1], p[3 * k + 2]);
    if (!((P[k] * (x - pk)).norm() < tol)) return false;
  }
  return true;
}


std::vector<Flip> flip_triples(const Chain& c, double tol) {
  std::vector<Flip> out;
  for (int i = 0; i + 2 < c.n; ++i) {
    const Eigen::Map<const Eigen::Vector3d> a(c.w.data() + 3 * i), b(c.w.data() + 3 * i + 3),
        cc(c.w.data() + 3 * i + 6);
    if (std::abs(a.dot(b)) < tol && std::abs(b.dot(cc)) < tol && lines_meet(c.w.data() + 3 * i, c.p.data() + 3 * i, tol))
      out.push_back(Flip{i, 2.0 * std::atan2(b.dot(cc.cross(a)), a.dot(cc))});
  }
  return out;
}

void spread_symmetries(double* theta, long K, int n, const double* lower, const double* upper,
                       const int* turn_cols, int n_turn, const Flip* flips, int n_flip, std::uint64_t seed) {
  for (long k = 0; k < K; ++k) {
    double* t = theta + k * n;
    std::uint64_t s = seed ^ (0xD1B54A32D192ED03ULL * (std::uint64_t)(k + 1));
    for (int f = 0; f < n_flip; ++f) {
      const int i = flips[f].first;
      const double a[3] = {lowest_turn(t[i] + kPi, lower[i]),
                           lowest_turn(flips[f].mirror - t[i + 1], lower[i + 1]),
                           lowest_turn(t[i + 2] + kPi, lower[i + 2])};
      const bool fits = a[0] <= upper[i] && a[1] <= upper[i + 1] && a[2] <= upper[i + 2];
      if (uniform01(s) < 0.5 && fits)
        for (int j = 0; j < 3; ++j) t[i + j] = a[j];
    }
    for (int c = 0; c < n_turn; ++c) {
      const int j = turn_cols[c];
      const double lo = lower[j], hi = upper[j], x = t[j];
      const double k_lo = std::ceil((lo - x) / kTwoPi - 1e-12);
      const double count = std::floor((hi - x) / kTwoPi + 1e-12) - k_lo + 1;
      if (!(count >= 1)) continue;
      const double y = x + kTwoPi * (k_lo + std::floor(uniform01(s) * count));
      if (y >= lo && y <= hi) t[j] = y;
    }
  }
}

}  // namespace morphik
