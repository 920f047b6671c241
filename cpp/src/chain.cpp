#include "morphik/chain.hpp"

#include <algorithm>
#include <cmath>

namespace morphik {

Chain network_view(const Chain& canonical) {
  Chain v = canonical;
  for (int i = 0; i < v.n; ++i) {
    const double mid = 0.5 * (v.lower[i] + v.upper[i]);
    v.lower[i] = std::max(v.lower[i], mid - kPi);
    v.upper[i] = std::min(v.upper[i], mid + kPi);
  }
  return v;
}

void JointMap::to_q(const double* angles, double* q) const {
  for (int i = 0; i < nq; ++i) q[i] = q_ref[i];
  for (size_t k = 0; k < idx_q.size(); ++k) {
    if (continuous[k]) {
      q[idx_q[k]] = std::cos(angles[k]);
      q[idx_q[k] + 1] = std::sin(angles[k]);
    } else {
      q[idx_q[k]] = angles[k];
    }
  }
}

void JointMap::from_q(const double* q, double* angles) const {
  for (size_t k = 0; k < idx_q.size(); ++k)
    angles[k] = continuous[k] ? std::atan2(q[idx_q[k] + 1], q[idx_q[k]]) : q[idx_q[k]];
}

}  // namespace morphik
