#include "morphik/pipeline.hpp"
#include "morphik/parallel.hpp"
#include "morphik/random.hpp"
#include "scratch.hpp"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <vector>

namespace morphik {

namespace {

// Scratch tags: one per buffer that may be alive at the same time as another on one thread (scratch.hpp).
enum : int { kPolishPE, kPolishRE, kScore, kRescueOrder, kRestartOrder, kRestartEP, kRestartEO, kRestartScore,
             kRestartStarts, kLastStep, kSelectOrder, kSelectStart, kFinalStarts, kFinalEP, kFinalEO, kFinalFound,
             kBatchBest, kBatchFailing, kBatchFail, kBatchSolved, kRestartOK, kLazyOrder, kLazyStart, kBatchDone };

struct Polish {
  const ChainView& c;
  const double *lower, *upper;
  // `steps` DLS steps on q (n, in place); returns the final (position, orientation) errors.
  void operator()(double* q, const Pose& T, const DLSOptions& o, int steps, double& ep, double& eo) const {
    DLSOptions opt = o;
    opt.steps = steps;
    Scratch<double, kPolishPE> pe(steps + 1);
    Scratch<double, kPolishRE> re(steps + 1);
    dls(c, lower, upper, q, T, opt, pe.data(), re.data());
    ep = pe[steps];
    eo = re[steps];
  }
};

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

namespace {

// Whether the lazy polish applies: asked for, a selection to make, and seeds to polish.
bool lazy(const PipelineOptions& opt) { return opt.lazy && opt.select && opt.polish_steps > 0; }

// One target's candidates through the stages; the scores are kept beside the errors.
struct Target {
  const ChainView& c;
  const double *lower, *upper;
  double* theta;
  int S;
  const Pose& T;
  const PipelineOptions& opt;
  double *ep, *eo;
  bool* ok;
  Polish polish;
  Scratch<double, kScore> score;

  Target(const ChainView& c_, const double* lo, const double* hi, double* th, int S_, const Pose& T_,
         const PipelineOptions& o, double* ep_, double* eo_, bool* ok_)
      : c(c_), lower(lo), upper(hi), theta(th), S(S_), T(T_), opt(o), ep(ep_), eo(eo_), ok(ok_),
        polish{c_, lo, hi}, score(S_) {}

  // The flags and score of candidate s after its errors changed (the veto asked only of in-spec ones).
  void update(int s) {
    ok[s] = in_spec(opt, ep[s], eo[s]) && opt.admissible(theta + s * c.n);
    score[s] = spec_score(opt, ep[s], eo[s]);
  }
  // The scores of candidates whose flags an earlier stage wrote (ok kept: the veto is not asked again).
  void rescore() {
    for (int s = 0; s < S; ++s) score[s] = spec_score(opt, ep[s], eo[s]);
  }
  bool accepted(const double* q, double e_p, double e_o) const { return in_spec(opt, e_p, e_o) && opt.admissible(q); }
  // The score that the rescue ranks by: a vetoed candidate (in spec, refused by the veto) ranks behind every
  // other, so the refinement skips it and restarts replace it first; without a veto, the score itself.
  static constexpr double kVetoed = 1e12;
  double rank(int s) const { return score[s] + (!ok[s] && in_spec(opt, ep[s], eo[s]) ? kVetoed : 0.0); }
  bool any_ok() const {
    for (int s = 0; s < S; ++s)
      if (ok[s]) return true;
    return false;
  }
  double best_score() const { return *std::min_element(score.begin(), score.end()); }
  bool failing() const { return opt.polish_steps > 0 && !any_ok(); }

  // `polish_steps` on every seed.
  void polish_seeds() {
    for (int s = 0; s < S; ++s) {
      polish(theta + s * c.n, T, opt.dls, opt.polish_steps, ep[s], eo[s]);
      update(s);
    }
  }

  // `polish_seeds` best first by the seeds' own errors, stopping at the first seed in spec after `polish_steps`
  // that the final polish takes to kPrecision (written to `selected`, true). Where none does, every seed is
  // polished as `polish_seeds` polishes it and false returned: the stages after it then run unchanged, on the
  // same candidates. A good prior's best seed is usually the first one polished, so the others cost one FK each.
  bool polish_seeds_lazily(double* selected, Selected& out) {
    const int n = c.n;
    for (int s = 0; s < S; ++s) {
      polish(theta + s * n, T, opt.dls, 0, ep[s], eo[s]);
      ok[s] = false;
      score[s] = spec_score(opt, ep[s], eo[s]);
    }
    Scratch<int, kLazyOrder> order(S);
    std::iota(order.begin(), order.end(), 0);
    stable_order(order.data(), S, [&](int s) { return score[s]; });
    bool looking = true;  // until the first seed in spec: settled, or not (then the rest are only polished)
    for (int s : order) {
      polish(theta + s * n, T, opt.dls, opt.polish_steps, ep[s], eo[s]);
      update(s);
      if (!looking || !ok[s]) continue;
      if (opt.final_steps > 0 && settle(s)) {
        std::copy(theta + s * n, theta + (s + 1) * n, selected);
        out = Selected{s, ep[s], eo[s], true};
        return true;
      }
      looking = false;
    }
    return false;
  }

  // Whether in-spec candidate s polishes to kPrecision (and the veto still accepts it); if so it is replaced by
  // that polish, so that the selection picks it and its own final polish has nothing left to do.
  bool settle(int s) {
    if (!settles(theta + s * c.n, ep[s], eo[s])) return false;
    score[s] = spec_score(opt, ep[s], eo[s]);
    return true;
  }

  // Whether the configuration q (n) polishes to kPrecision (and the veto accepts it); if so q and its errors
  // become that polish's.
  bool settles(double* q, double& q_ep, double& q_eo) {
    const int n = c.n;
    Scratch<double, kLazyStart> start(n);
    std::copy(q, q + n, start.begin());
    double e_p, e_o;
    polish_to_precision(start.data(), e_p, e_o);
    if (!exact(e_p, e_o) || !accepted(start.data(), e_p, e_o)) return false;
    std::copy(start.begin(), start.end(), q);
    q_ep = e_p;
    q_eo = e_o;
    return true;
  }

  // A target none of whose seeds reached it: `refine_steps` more on its best few, then the restarts.
  void rescue(std::uint64_t stream) {
    const int n = c.n;
    if (opt.refine_steps > 0) {
      Scratch<int, kRescueOrder> order(S);
      std::iota(order.begin(), order.end(), 0);
      stable_order(order.data(), S, [&](int s) { return rank(s); });
      for (int j = 0; j < std::min(opt.refine_candidates, S); ++j) {
        const int s = order[j];
        polish(theta + s * n, T, opt.dls, opt.refine_steps, ep[s], eo[s]);
        update(s);
        if (ok[s] && lazy(opt) && settle(s)) break;  // the first that polishes exactly
      }
    }
    if (opt.restarts > 0 && !any_ok()) restart(stream);
  }

  // A fresh seed uniform within the limits into q (n), polished `restart_steps` steps.
  void uniform_start(double* q, std::uint64_t& stream, double& e_p, double& e_o) {
    for (int i = 0; i < c.n; ++i) q[i] = lower[i] + (upper[i] - lower[i]) * uniform01(stream);
    polish(q, T, opt.dls, opt.restart_steps, e_p, e_o);
  }

  // Up to `restart_rounds` rounds of `restarts` uniform restarts (as many as asked, whatever S): the starts,
  // best first, replace the worst candidates where they score better (the best S of both are kept). Lazily
  // (`lazy(opt)`), a round ends at its first start in spec that polishes to kPrecision: the starts after it
  // would only cost (where none does, the rounds run exactly as without it).
  void restart(std::uint64_t stream) {
    const int n = c.n, k = opt.restarts;
    Scratch<int, kRestartOrder> order(k);
    Scratch<double, kRestartEP> start_ep(k);
    Scratch<double, kRestartEO> start_eo(k);
    Scratch<double, kRestartScore> start_score(k);
    Scratch<double, kRestartStarts> starts(k * n);
    Scratch<char, kRestartOK> start_ok(k);
    for (int round = 0; k > 0 && round < opt.restart_rounds && !any_ok(); ++round) {
      int made = 0;
      while (made < k) {  // each start's flag and rank, the veto asked once
        const int j = made++;
        uniform_start(starts.data() + j * n, stream, start_ep[j], start_eo[j]);
        const bool spec = in_spec(opt, start_ep[j], start_eo[j]);
        start_ok[j] = spec && opt.admissible(starts.data() + j * n);
        start_score[j] = spec_score(opt, start_ep[j], start_eo[j]) + (spec && !start_ok[j] ? kVetoed : 0.0);
        if (start_ok[j] && lazy(opt) && opt.final_steps > 0 &&
            settles(starts.data() + j * n, start_ep[j], start_eo[j])) {
          start_score[j] = spec_score(opt, start_ep[j], start_eo[j]);
          break;
        }
      }
      std::iota(order.begin(), order.begin() + made, 0);
      stable_order(order.data(), made, [&](int j) { return start_score[j]; });
      for (int idx = 0; idx < made; ++idx) {
        const int j = order[idx];
        int s = 0;  // the current worst
        for (int m = 1; m < S; ++m)
          if (rank(m) > rank(s)) s = m;
        if (!(start_score[j] < rank(s))) break;
        std::copy(starts.begin() + j * n, starts.begin() + (j + 1) * n, theta + s * n);
        ep[s] = start_ep[j];
        eo[s] = start_eo[j];
        ok[s] = start_ok[j];
        score[s] = spec_score(opt, ep[s], eo[s]);
      }
    }
  }

  // One more step from below kPrecision (quadratic convergence: down to rounding, ~1e-16), kept where better.
  void last_step(double* q, double& e_p, double& e_o) {
    DLSOptions one = opt.dls;
    one.pos_tol = one.rot_tol = 0.0;
    one.adaptive_power = 2.0;
    Scratch<double, kLastStep> x(c.n);
    std::copy(q, q + c.n, x.begin());
    double p2, o2;
    polish(x.data(), T, one, 1, p2, o2);
    if (spec_score(opt, p2, o2) < spec_score(opt, e_p, e_o)) {
      std::copy(x.begin(), x.end(), q);
      e_p = p2;
      e_o = o2;
    }
  }

  // The final polish of q (n, in place): up to `steps` (default `final_steps`) steps towards kPrecision, active
  // set at the limits, damping fading as the error squared; from below kPrecision, the last step.
  void polish_to_precision(double* q, double& e_p, double& e_o, int steps = -1) {
    DLSOptions full = opt.dls;
    full.pos_tol = full.rot_tol = kPrecision;
    full.active_set = true;     // solutions with joints at their limits converge too
    full.adaptive_power = 2.0;  // and near-singular ones in a few steps
    polish(q, T, full, steps < 0 ? opt.final_steps : steps, e_p, e_o);
    if (exact(e_p, e_o)) last_step(q, e_p, e_o);
  }

  bool exact(double e_p, double e_o) const {
    return (opt.dls.pos_weight == 0.0 || e_p < kPrecision) && (opt.dls.rot_weight == 0.0 || e_o < kPrecision);
  }

  // The most accurate in-spec candidate (else the most accurate one), polished to kPrecision; where it stops
  // short (a slow basin, a limit in the way), the next in-spec candidates are polished in turn, and where all
  // of them stop short (the only branch found has its exact solution beyond a limit), one round of uniform
  // restarts looks for another branch (`stream`: the draws).
  Selected select(double* selected, std::uint64_t stream) {
    const int n = c.n;
    Scratch<int, kSelectOrder> order(S);
    std::iota(order.begin(), order.end(), 0);
    stable_order(order.data(), S, [&](int s) { return ok[s] ? score[s] : score[s] + 1e12; });
    Selected out;
    out.pick = order[0];
    out.ep = ep[out.pick];
    out.eo = eo[out.pick];
    out.ok = ok[out.pick];
    std::copy(theta + out.pick * n, theta + (out.pick + 1) * n, selected);
    if (opt.polish_steps == 0 || opt.final_steps == 0) return out;
    Scratch<double, kSelectStart> start(n);
    const int tries = out.ok ? std::max(1, std::min(opt.final_candidates, S)) : 1;
    for (int j = 0; j < tries && (j == 0 || ok[order[j]]) && !exact(out.ep, out.eo); ++j) {
      const int s = order[j];
      std::copy(theta + s * n, theta + (s + 1) * n, start.begin());
      double e_p, e_o;  // a best effort far from spec takes fewer steps (final_polish_steps)
      polish_to_precision(start.data(), e_p, e_o, final_polish_steps(opt.final_steps, score[s], ok[s]));
      const bool spec = accepted(start.data(), e_p, e_o);
      if (spec_score(opt, e_p, e_o) < spec_score(opt, out.ep, out.eo) && (spec || !out.ok)) {
        std::copy(start.begin(), start.end(), selected);
        out.pick = s;
        out.ep = e_p;
        out.eo = e_o;
        out.ok = spec;
      }
    }
    const int k = opt.restarts;
    if (!out.ok || exact(out.ep, out.eo) || k == 0) return out;
    Scratch<double, kFinalStarts> starts(k * n);
    Scratch<double, kFinalEP> s_ep(k);
    Scratch<double, kFinalEO> s_eo(k);
    Scratch<int, kFinalFound> found(k);
    int n_found = 0;
    for (int j = 0; j < k; ++j) {
      uniform_start(starts.data() + j * n, stream, s_ep[j], s_eo[j]);
      if (accepted(starts.data() + j * n, s_ep[j], s_eo[j])) found[n_found++] = j;
    }
    stable_order(found.data(), n_found, [&](int j) { return spec_score(opt, s_ep[j], s_eo[j]); });
    for (int m = 0; m < n_found && m < std::max(1, opt.final_candidates) && !exact(out.ep, out.eo); ++m) {
      double* q = starts.data() + found[m] * n;
      double e_p, e_o;
      polish_to_precision(q, e_p, e_o);
      if (accepted(q, e_p, e_o) && spec_score(opt, e_p, e_o) < spec_score(opt, out.ep, out.eo)) {
        std::copy(q, q + n, selected);
        out.pick = -1;  // a restart of the final stage, not one of the candidates
        out.ep = e_p;
        out.eo = e_o;
      }
    }
    return out;
  }
};

std::uint64_t target_stream(std::uint64_t seed, long b) { return seed ^ (0xD1B54A32D192ED03ULL * (std::uint64_t)(b + 1)); }
// The final stage's restart draws: a stream of their own, apart from the restarts'.
std::uint64_t final_stream(std::uint64_t stream) { return stream ^ 0x9E3779B97F4A7C15ULL; }

}  // namespace

Selected solve_candidates(const ChainView& c, const double* lower, const double* upper, double* theta, int S,
                          const Pose& T, const PipelineOptions& opt, std::uint64_t stream, double* ep, double* eo,
                          bool* ok, double* selected) {
  Target t(c, lower, upper, theta, S, T, opt, ep, eo, ok);
  if (lazy(opt)) {
    Selected out;
    if (t.polish_seeds_lazily(selected, out)) return out;
  } else {
    t.polish_seeds();
  }
  if (t.failing()) t.rescue(stream);
  return opt.select ? t.select(selected, final_stream(stream)) : Selected{};
}

void solve_batch(const ChainView& c, const double* lower, const double* upper, double* theta, long B, int S,
                 const Pose* targets, const PipelineOptions& opt, std::uint64_t seed, double* ep, double* eo, bool* ok,
                 Selected* picks, double* selected) {
  const int n = c.n;
  auto target = [&](long b) {
    return Target(c, lower, upper, theta + b * S * n, S, targets[b], opt, ep + b * S, eo + b * S, ok + b * S);
  };
  const long grain = std::max<long>(1, 256 / S);
  Scratch<double, kBatchBest> best(B);
  Scratch<char, kBatchFailing> failing(B);
  Scratch<char, kBatchDone> done(B);  // selected by the lazy polish
  parallel_for(B, [&](long b) {
    Target t = target(b);
    done[b] = lazy(opt) && t.polish_seeds_lazily(selected + b * n, picks[b]);
    if (!lazy(opt)) t.polish_seeds();
    failing[b] = t.failing();
    best[b] = t.best_score();
  }, grain);
  Scratch<long, kBatchFail> fail_ids(B);
  long n_fail = 0;
  for (long b = 0; b < B; ++b)
    if (failing[b]) fail_ids[n_fail++] = b;
  long* fail = fail_ids.data();
  // the rescue (refinement, then restarts) of the failing targets: nearest to spec first (ties by index:
  // reproducible), in chunks of `cap`, the next chunk only while rescues keep paying (a batch of unreachable
  // targets stops after one chunk)
  stable_order(fail, n_fail, [&](long b) { return best[b]; });
  const long cap = std::max<long>(1, std::max<long>(opt.restart_targets, (long)std::ceil(opt.restart_share * (double)B)));
  for (long lo = 0; lo < n_fail;) {
    const long hi = std::min<long>(n_fail, lo + cap);
    Scratch<char, kBatchSolved> solved(hi - lo);
    std::fill(solved.begin(), solved.end(), 0);
    parallel_for(hi - lo, [&](long j) {
      const long b = fail[lo + j];
      Target t = target(b);
      t.rescore();
      t.rescue(target_stream(seed, b));
      solved[j] = t.any_ok();
    }, 1);
    const long got = std::count(solved.begin(), solved.end(), 1);
    lo = hi;
    if ((double)got < opt.restart_yield * (double)solved.size()) break;
  }
  if (!opt.select) return;
  parallel_for(B, [&](long b) {
    if (done[b]) return;
    Target t = target(b);
    t.rescore();
    picks[b] = t.select(selected + b * n, final_stream(target_stream(seed, b)));
  }, grain);
}

}  // namespace morphik
