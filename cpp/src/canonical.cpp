#include "morphik/canonical.hpp"

#include <cmath>
#include <stdexcept>

#include "morphik/kinematics.hpp"

namespace morphik {

namespace {

struct Screws {
  int n;
  std::vector<Vec3> w, p;
  Pose M;
};

Screws screws_of(const ChainView& c) {
  Screws s{c.n, {}, {}, {}};
  for (int i = 0; i < c.n; ++i) {
    s.w.push_back(c.axis(i).normalized());
    s.p.push_back(c.point(i));
  }
  s.M.R = c.tool_rotation();
  s.M.t = c.tool_position();
  return s;
}

// The same chain described with its zero at configuration q0: the screws and tool pose at q0.
Screws rehome(const Screws& s, const double* q0) {
  Screws out{s.n, {}, {}, {}};
  Pose T;
  for (int i = 0; i < s.n; ++i) {
    out.w.push_back(T.R * s.w[i]);
    out.p.push_back(T.R * s.p[i] + T.t);
    advance(T, s.w[i], s.p[i], q0[i]);
  }
  out.M.R = T.R * s.M.R;
  out.M.t = T.R * s.M.t + T.t;
  return out;
}

// Point on line (p0, w0) closest to line (pk, wk); the lines must not be parallel.
Vec3 closest_on_first(const Vec3& p0, const Vec3& w0, const Vec3& pk, const Vec3& wk) {
  const Vec3 d = p0 - pk;
  const double b = w0.dot(wk), dd = w0.dot(d), e = wk.dot(d);
  return p0 + ((b * e - dd) / (1.0 - b * b)) * w0;
}

// Canonical axis points: the first on axis 0 closest to the next non-parallel axis (or, with all axes
// parallel, closest to the tool), every later one closest to the previous point.
std::vector<Vec3> path_points(const Screws& s) {
  std::vector<Vec3> c(s.n);
  int next = -1;
  for (int k = 1; k < s.n && next < 0; ++k)
    if (s.w[0].cross(s.w[k]).norm() > kParallelTol) next = k;
  if (next > 0)
    c[0] = closest_on_first(s.p[0], s.w[0], s.p[next], s.w[next]);
  else
    c[0] = s.p[0] + s.w[0] * s.w[0].dot(s.M.t - s.p[0]);
  for (int i = 1; i < s.n; ++i) c[i] = s.p[i] + s.w[i] * s.w[i].dot(c[i - 1] - s.p[i]);
  return c;
}

double path_length(const std::vector<Vec3>& c, const Vec3& tool) {
  double L = 0.0;
  for (size_t i = 1; i < c.size(); ++i) L += (c[i] - c[i - 1]).norm();
  return L + (tool - c.back()).norm();
}

// The x directions allowed perpendicular to z: the first link point (or the tool) leaving axis 0, else the
// first axis line leaving it, else the tool's axes, else any perpendicular. A point or a tool axis fixes the
// direction; an axis is a line, so both directions along its perpendicular part are returned and the
// lexicographic tie-break chooses (a joint's sign convention must not choose the frame).
std::vector<Vec3> x_directions(const Screws& s, const std::vector<Vec3>& c, const Vec3& z, double L) {
  auto perp = [&](const Vec3& v) { return Vec3(v - z * z.dot(v)); };
  for (int i = 1; i <= s.n; ++i) {
    const Vec3 v = perp((i < s.n ? c[i] : s.M.t) - c[0]);
    if (v.norm() > kLengthTol * L) return {v.normalized()};
  }
  for (int i = 1; i < s.n; ++i) {
    const Vec3 v = perp(s.w[i]);
    if (v.norm() > kParallelTol) return {v.normalized(), -v.normalized()};
  }
  for (int k = 0; k < 3; ++k) {
    const Vec3 v = perp(s.M.R.col(k));
    if (v.norm() > kParallelTol) return {v.normalized()};
  }
  const Vec3 v = perp(std::abs(z.x()) < 0.9 ? Vec3::UnitX() : Vec3::UnitY());  // unreachable: M.R is a rotation
  return {v.normalized()};
}

// Half-range h of a joint's canonical limits [-h, h] around mid: the largest h <= (upper - lower) / 2 whose
// mapped limits mid +- h round into [lower, upper], so q = mid + flip * theta never leaves the limits.
double inner_half(double lower, double upper, double mid) {
  double h = 0.5 * (upper - lower);
  while (h > 0 && (mid + h > upper || mid - h < lower)) h = std::nextafter(h, 0.0);
  return h;
}

struct Candidate {
  std::vector<double> params;  // w, p, lower, upper, M (row-major): the tie-break vector
  CanonicalResult result;
};

Candidate build(const Screws& s, const std::vector<Vec3>& c, double L, double first_sign, const Vec3& x,
                const double* half) {
  const int n = s.n;
  const Vec3 z = first_sign * s.w[0];
  const Vec3 y = z.cross(x);
  Mat3 B;
  B.col(0) = x;
  B.col(1) = y;
  B.col(2) = z;
  const Mat3 Bt = B.transpose();
  const double scale = 1.0 / L;
  CanonicalResult r;
  r.n = n;
  r.scale = scale;
  r.flips.assign(n, 1.0);
  for (int i = 0; i < n; ++i) {
    Vec3 wc = Bt * s.w[i];
    if (i == 0) {
      r.flips[0] = first_sign;
      wc = Vec3::UnitZ();
    } else {
      for (int k = 0; k < 3; ++k) {
        if (std::abs(wc(k)) > kComponentTol) {
          if (wc(k) < 0) {
            wc = -wc;
            r.flips[i] = -1.0;
          }
          break;
        }
      }
    }
    const Vec3 pc = scale * (Bt * (c[i] - c[0]));
    for (int k = 0; k < 3; ++k) {
      r.w.push_back(wc(k));
      r.p.push_back(pc(k));
    }
    r.lower.push_back(-half[i]);
    r.upper.push_back(half[i]);
  }
  Pose Mc;
  Mc.R = Bt * s.M.R;
  Mc.t = scale * (Bt * (s.M.t - c[0]));
  pose_to(Mc, r.M);
  Pose base;
  base.R = B;
  base.t = c[0];
  pose_to(base, r.base);
  Candidate cand;
  cand.params = r.w;
  cand.params.insert(cand.params.end(), r.p.begin(), r.p.end());
  cand.params.insert(cand.params.end(), r.lower.begin(), r.lower.end());
  cand.params.insert(cand.params.end(), r.upper.begin(), r.upper.end());
  cand.params.insert(cand.params.end(), r.M, r.M + 16);
  cand.result = std::move(r);
  return cand;
}

// a < b lexicographically, entries within kTieTol counting as equal.
bool lex_less(const std::vector<double>& a, const std::vector<double>& b) {
  for (size_t i = 0; i < a.size(); ++i) {
    if (std::abs(a[i] - b[i]) > kTieTol) return a[i] < b[i];
  }
  return false;
}

}  // namespace

CanonicalResult canonicalize(const ChainView& c, const double* lower, const double* upper) {
  if (c.n < 1) throw std::invalid_argument("chain has no joints");
  std::vector<double> mid(c.n), half(c.n);
  for (int i = 0; i < c.n; ++i) {
    mid[i] = 0.5 * (lower[i] + upper[i]);
    half[i] = inner_half(lower[i], upper[i], mid[i]);
  }
  const Screws s = rehome(screws_of(c), mid.data());
  const std::vector<Vec3> pts = path_points(s);
  const double L = path_length(pts, s.M.t);
  if (!(L > 1e-12)) throw std::invalid_argument("chain has zero total length: no canonical scale");
  // Every sign choice is a candidate: z along either direction of axis 0, and x along either direction of an
  // axis line when an axis fixes it (x is perpendicular to z, so it does not depend on z's sign).
  const std::vector<Vec3> xs = x_directions(s, pts, s.w[0], L);
  Candidate best;
  bool have = false;
  for (double first_sign : {1.0, -1.0}) {
    for (const Vec3& x : xs) {
      Candidate cand = build(s, pts, L, first_sign, x, half.data());
      if (!have || lex_less(cand.params, best.params)) {
        best = std::move(cand);
        have = true;
      }
    }
  }
  CanonicalResult out = std::move(best.result);
  out.offsets = mid;
  return out;
}

double reach(const ChainView& c) {
  const Screws s = screws_of(c);
  const std::vector<Vec3> pts = path_points(s);
  return path_length(pts, s.M.t);
}

}  // namespace morphik
