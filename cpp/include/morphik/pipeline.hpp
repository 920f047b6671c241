// The candidate stages of a solve for one target, in one call: polish every seed, refine the best few when
// none reached the target, uniform restarts as the last resort, then select the most accurate in-spec
// candidate and polish it to machine precision. The same stages as the step-by-step Python path
// (`morphik.Solver` with a geometry model, or `closest_to`), without a round trip per stage.
#pragma once
#include <cstdint>

#include "morphik/dls.hpp"
#include "morphik/types.hpp"

namespace morphik {

// A veto beyond the tolerances (e.g. self-collision): accept(context, theta) with a candidate's canonical angles
// (n); false makes an in-spec candidate count as out of spec in every stage (rescue, selection, final polish).
// It is called only on in-spec candidates, possibly from several threads at once. accept nullptr: no veto.
struct Admissible {
  bool (*accept)(void* context, const double* theta) = nullptr;
  void* context = nullptr;
  bool operator()(const double* theta) const { return accept == nullptr || accept(context, theta); }
};

struct PipelineOptions {
  DLSOptions dls;          // damping, weights, adaptive; pos_tol/rot_tol: early stop (0: off)
  double pos_spec = 1e-3;  // in spec: position error < pos_spec (chain units) where pos_weight > 0 ...
  double rot_spec = 0.0174532925199432957;  // ... and orientation error < rot_spec [rad] where rot_weight > 0
  int polish_steps = 8;    // 0: errors of the seeds only, no refinement, no restarts, no final polish
  int refine_steps = 30;   // more steps on the best `refine_candidates` seeds of a target none reached
  int refine_candidates = 4;
  int restarts = 16;       // uniform seeds within the limits replacing the worst candidates, per round
  int restart_rounds = 5;
  int restart_steps = 20;
  int final_steps = 20;    // steps on the selected candidate, until kPrecision (machine precision, near enough);
                           // a best effort far from spec (score over 10) takes at most 5
  int final_candidates = 4;  // in-spec candidates tried in turn, best first, until one polishes to kPrecision
  // The rescue per batch: the targets that no candidate reached get the refinement and the restarts in chunks
  // of `max(restart_targets, ceil(restart_share * B))`, nearest to spec first; the next chunk starts only while
  // at least `restart_yield` of the last one got solved. A batch of unreachable targets then costs a bounded
  // multiple of a reachable one, while a batch the seeds serve badly still gets every rescue; the bound is a
  // count, not a time, so a given seed reproduces the same result.
  int restart_targets = 8;
  double restart_share = 0.015;
  double restart_yield = 0.25;
  bool select = true;      // false: candidates only (the caller selects, e.g. nearest a reference)
  // With `select`: the seeds polished best first by their own errors, the first in spec that polishes to
  // kPrecision selected at once (the rest keep their seeds and errors, not in spec); the refinement of a failing
  // target stops at its first candidate that polishes to kPrecision, and a round of restarts at its first start
  // that does; where none does, the stages run exactly as without it. Off: every seed polished, the most
  // accurate selected.
  bool lazy = false;
  Admissible admissible;   // in spec also needs this veto's consent (none by default)
};

// The final polish's goal: position (chain units) and orientation [rad] errors below it count as exact.
constexpr double kPrecision = 1e-11;

// The final polish's steps on a selected candidate with spec score `score` (errors in units of their
// tolerances): all `final_steps`, but a best effort far from spec (out of spec, score over 10) takes at most 5.
// Beyond reach, or at an orientation the arm cannot take, more steps trade position against orientation without
// getting nearer, and made a batch of unreachable targets cost 6-7x a reachable one (results/precision.md); near
// spec, where the steps may still converge, all of them are taken.
constexpr int final_polish_steps(int final_steps, double score, bool in_spec) {
  return (!in_spec && score > 10.0 && final_steps > 5) ? 5 : final_steps;
}

// Whether errors (ep, eo) are within the spec tolerances (components of weight 0 ignored).
bool in_spec(const PipelineOptions& opt, double ep, double eo);
// Errors in units of their spec tolerances, summed over the components of non-zero weight.
double spec_score(const PipelineOptions& opt, double ep, double eo);

struct Selected {
  int pick = 0;            // the selected candidate's index (-1: a restart of the final stage)
  double ep = 0.0, eo = 0.0;
  bool ok = false;
};

// Runs the stages on the S candidates `theta (S*n)` of one target (in place), writing their errors ep, eo (S)
// and in-spec flags ok (S); with `opt.select` writes the selected configuration into `selected (n)`.
// Restart draws come from a generator seeded with `stream` (a solve reproduces exactly for a given stream).
Selected solve_candidates(const ChainView& c, const double* lower, const double* upper, double* theta, int S,
                          const Pose& target, const PipelineOptions& opt, std::uint64_t stream, double* ep,
                          double* eo, bool* ok, double* selected);

// The same stages on B targets `targets (B)` with candidates `theta (B*S*n)`, in parallel, restarts bounded
// per batch (`PipelineOptions::restart_targets`, `restart_share`, `restart_yield`); target b's restarts follow the stream
// `seed ^ (0xD1B54A32D192ED03 * (b + 1))`, so a result does not depend on the thread count. Writes ep, eo, ok
// (B*S), and with `opt.select` picks (B) and selected (B*n).
void solve_batch(const ChainView& c, const double* lower, const double* upper, double* theta, long B, int S,
                 const Pose* targets, const PipelineOptions& opt, std::uint64_t seed, double* ep, double* eo, bool* ok,
                 Selected* picks, double* selected);

}  // namespace morphik
