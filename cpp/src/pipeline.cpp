#include "morphik/pipeline.hpp"
#include "morphik/random.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <vector>

namespace morphik {

namespace {

struct Polish {
  const ChainView& c;
  const double *lower, *upper;
  std::vector<double>&pe, &re;
  // `steps` DLS steps on q (n, in place); returns the final (position, orientation) errors.
  void operator()(double* q, const Pose& T, const DLSOptions& o, int steps, double& ep, double& eo) {
    DLSOptions opt = o;
    opt.steps = steps;
    pe.resize(steps + 1);
    re.resize(steps + 1);
    dls(c, lower, upper, q, T, opt, pe.data(), re.data());
    ep = pe[steps];
    eo = re[steps];
  }
};

// A stable sort of `order` by `less` without std::stable_sort's temporary buffer (an allocation) on small ranges;
// the result is the same (a stable order is unique).
template <class Less>
void stable_order(std::vector<int>& order, Less less) {
  if (order.size() > 64) {
    std::stable_sort(order.begin(), order.end(), less);
    return;
  }
  for (size_t i = 1; i < order.size(); ++i) {
    const int v = order[i];
    size_t j = i;
    for (; j > 0 && less(v, order[j - 1]); --j) order[j] = order[j - 1];
    order[j] = v;
  }
}

}  // namespace

bool in_spec(const PipelineOptions& opt, double ep, double eo) {
  return (opt.dls.pos_weight == 0.0 || ep < opt.pos_spec) && (opt.dls.rot_weight == 0.0 || eo < opt.rot_spec);
}

double spec_score(const PipelineOptions& opt, double ep, double eo) {
  double s = 0.0;
  if (opt.dls.pos_weight > 0.0) s += ep / opt.pos_spec;
  if (opt.dls.rot_weight > 0.0) s += eo / opt.rot_spec;
  return s;
}

void PipelineScratch::reserve(int S, int n, const PipelineOptions& opt) {
  const int k = std::max(0, std::min(opt.restarts, S));
  const int steps = std::max({opt.polish_steps, opt.refine_steps, opt.restart_steps, opt.final_steps, 0});
  score.reserve(S);
  order.reserve(S);
  worst.reserve(k);
  start.reserve(n);
  start_ep.reserve(k);
  start_eo.reserve(k);
  starts.reserve((size_t)k * n);
  pe.reserve(steps + 1);
  re.reserve(steps + 1);
}

Selected solve_candidates(const ChainView& c, const double* lower, const double* upper, double* theta, int S,
                          const Pose& T, const PipelineOptions& opt, std::uint64_t stream, double* ep, double* eo,
                          bool* ok, double* selected) {
  PipelineScratch scratch;
  return solve_candidates(c, lower, upper, theta, S, T, opt, stream, ep, eo, ok, selected, scratch);
}

Selected solve_candidates(const ChainView& c, const double* lower, const double* upper, double* theta, int S,
                          const Pose& T, const PipelineOptions& opt, std::uint64_t stream, double* ep, double* eo,
                          bool* ok, double* selected, PipelineScratch& ws) {
  const int n = c.n;
  Polish polish{c, lower, upper, ws.pe, ws.re};
  std::vector<double>& score = ws.score;
  score.resize(S);
  auto any_ok = [&] {
    for (int s = 0; s < S; ++s)
      if (ok[s]) return true;
    return false;
  };
  auto update = [&](int s) {
    ok[s] = in_spec(opt, ep[s], eo[s]);
    score[s] = spec_score(opt, ep[s], eo[s]);
  };
  for (int s = 0; s < S; ++s) {
    polish(theta + s * n, T, opt.dls, opt.polish_steps, ep[s], eo[s]);
    update(s);
  }
  std::vector<int>& order = ws.order;
  order.resize(S);
  std::vector<double>& start = ws.start;
  start.resize(n);
  if (opt.polish_steps > 0 && !any_ok()) {
    if (opt.refine_steps > 0) {  // more steps on the best few
      const int k = std::min(opt.refine_candidates, S);
      std::iota(order.begin(), order.end(), 0);
      stable_order(order, [&](int a, int b) { return score[a] < score[b]; });
      for (int j = 0; j < k; ++j) {
        const int s = order[j];
        polish(theta + s * n, T, opt.dls, opt.refine_steps, ep[s], eo[s]);
        update(s);
      }
    }
    const int k = std::min(opt.restarts, S);
    std::vector<double>&start_ep = ws.start_ep, &start_eo = ws.start_eo, &starts = ws.starts;
    start_ep.resize(k);
    start_eo.resize(k);
    starts.resize((size_t)k * n);
    for (int round = 0; k > 0 && round < opt.restart_rounds && !any_ok(); ++round) {
      for (int j = 0; j < k; ++j) {  // fresh uniform seeds, polished
        double* q = starts.data() + j * n;
        for (int i = 0; i < n; ++i) q[i] = lower[i] + (upper[i] - lower[i]) * uniform01(stream);
        polish(q, T, opt.dls, opt.restart_steps, start_ep[j], start_eo[j]);
      }
      // the j-th start replaces the j-th worst candidate where it scores better
      std::iota(order.begin(), order.end(), 0);
      stable_order(order, [&](int a, int b) { return score[a] > score[b]; });
      std::vector<int>& worst = ws.worst;
      worst.assign(order.begin(), order.begin() + k);
      for (int j = 0; j < k; ++j) {
        const int s = worst[j];
        if (spec_score(opt, start_ep[j], start_eo[j]) < score[s]) {
          std::copy(starts.begin() + j * n, starts.begin() + (j + 1) * n, theta + s * n);
          ep[s] = start_ep[j];
          eo[s] = start_eo[j];
          update(s);
        }
      }
    }
  }
  Selected out;
  if (!opt.select) return out;
  double best = INFINITY;
  for (int s = 0; s < S; ++s) {  // the most accurate in-spec candidate, else the most accurate one
    const double v = ok[s] ? score[s] : score[s] + 1e12;
    if (v < best) {
      best = v;
      out.pick = s;
    }
  }
  out.ep = ep[out.pick];
  out.eo = eo[out.pick];
  out.ok = ok[out.pick];
  std::copy(theta + out.pick * n, theta + (out.pick + 1) * n, selected);
  if (opt.polish_steps > 0 && opt.final_steps > 0) {  // down to machine precision, kept where it is better
    std::copy(selected, selected + n, start.begin());
    DLSOptions full = opt.dls;
    full.pos_tol = full.rot_tol = 0.0;
    double e_p, e_o;
    polish(start.data(), T, full, opt.final_steps, e_p, e_o);
    const bool spec = in_spec(opt, e_p, e_o);
    if (spec_score(opt, e_p, e_o) < spec_score(opt, out.ep, out.eo) && (spec || !out.ok)) {
      std::copy(start.begin(), start.end(), selected);
      out.ep = e_p;
      out.eo = e_o;
      out.ok = spec;
    }
  }
  return out;
}

}  // namespace morphik
