#include "morphik/capsules.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "morphik/canonical.hpp"
#include "morphik/kinematics.hpp"

namespace morphik {

// Closest points between two segments (Ericson, Real-Time Collision Detection, 5.1.9).
double segment_distance(const Vec3& p1, const Vec3& q1, const Vec3& p2, const Vec3& q2) {
  const Vec3 d1 = q1 - p1, d2 = q2 - p2, r = p1 - p2;
  const double a = d1.squaredNorm(), e = d2.squaredNorm(), f = d2.dot(r);
  const double eps = 1e-300;
  double s, t;
  if (a <= eps && e <= eps) return r.norm();
  if (a <= eps) {
    s = 0.0;
    t = std::clamp(f / e, 0.0, 1.0);
  } else {
    const double cc = d1.dot(r);
    if (e <= eps) {
      t = 0.0;
      s = std::clamp(-cc / a, 0.0, 1.0);
    } else {
      const double b = d1.dot(d2), denom = a * e - b * b;
      s = denom > 1e-14 * a * e ? std::clamp((b * f - cc * e) / denom, 0.0, 1.0) : 0.0;
      t = (b * s + f) / e;
      if (t < 0.0) {
        t = 0.0;
        s = std::clamp(-cc / a, 0.0, 1.0);
      } else if (t > 1.0) {
        t = 1.0;
        s = std::clamp((b - cc) / a, 0.0, 1.0);
      }
    }
  }
  return ((p1 + s * d1) - (p2 + t * d2)).norm();
}

double self_collision_distance(const ChainView& c, const double* q, const double* radii) {
  const int n = c.n;
  double pts[3 * (kMaxJoints + 1)];
  link_points(c, q, pts);
  auto P = [&](int k) { return Vec3(pts[3 * k], pts[3 * k + 1], pts[3 * k + 2]); };
  double len[kMaxJoints], total = 0.0;
  for (int k = 0; k < n; ++k) total += (len[k] = (P(k + 1) - P(k)).norm());
  int kept[kMaxJoints], m = 0;
  for (int k = 0; k < n; ++k)
    if (len[k] > kLengthTol * std::max(total, 1e-300)) kept[m++] = k;
  double best = std::numeric_limits<double>::infinity();
  for (int a = 0; a < m; ++a) {
    for (int b = a + 2; b < m; ++b) {
      const int i = kept[a], j = kept[b];
      double between = 0.0;  // length of the links strictly between capsule i and capsule j
      for (int k = i + 1; k < j; ++k) between += len[k];
      if (between < radii[i] + radii[j]) continue;
      const double d = segment_distance(P(i), P(i + 1), P(j), P(j + 1)) - radii[i] - radii[j];
      best = std::min(best, d);
    }
  }
  return best;
}

}  // namespace morphik
