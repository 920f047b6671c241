// The candidate stages of a solve for one target, in one call: polish every seed, refine the best few when
// none reached the target, uniform restarts as the last resort, then select the most accurate in-spec
// candidate and polish it to machine precision. The same stages as the step-by-step Python path
// (`morphik.Solver` with a geometry model, or `closest_to`), without a round trip per stage.
#pragma once
#include <cstdint>
#include <vector>

#include "morphik/dls.hpp"
#include "morphik/types.hpp"

namespace morphik {

struct PipelineOptions {
  DLSOptions dls;          // damping, weights, adaptive; pos_tol/rot_tol: early stop (0: off)
  double pos_spec = 1e-3;  // in spec: position error < pos_spec (chain units) where pos_weight > 0 ...
  double rot_spec = 0.0174532925199432957;  // ... and orientation error < rot_spec [rad] where rot_weight > 0
  int polish_steps = 3;    // 0: errors of the seeds only, no refinement, no restarts, no final polish
  int refine_steps = 30;   // more steps on the best `refine_candidates` seeds of a target none reached
  int refine_candidates = 4;
  int restarts = 16;       // uniform seeds within the limits replacing the worst candidates, per round
  int restart_rounds = 3;
  int restart_steps = 60;
  int final_steps = 5;     // steps (no early stop) on the selected candidate
  bool select = true;      // false: candidates only (the caller selects, e.g. nearest a reference)
};

// Whether errors (ep, eo) are within the spec tolerances (components of weight 0 ignored).
bool in_spec(const PipelineOptions& opt, double ep, double eo);
// Errors in units of their spec tolerances, summed over the components of non-zero weight.
double spec_score(const PipelineOptions& opt, double ep, double eo);

struct Selected {
  int pick = 0;            // the selected candidate's index
  double ep = 0.0, eo = 0.0;
  bool ok = false;
};

// The pipeline's working buffers: reserved once (e.g. per Solver), a call within the reserved sizes allocates nothing.
struct PipelineScratch {
  std::vector<double> score, start, start_ep, start_eo, starts, pe, re;
  std::vector<int> order, worst;
  void reserve(int S, int n, const PipelineOptions& opt);
};

// Runs the stages on the S candidates `theta (S*n)` of one target (in place), writing their errors ep, eo (S)
// and in-spec flags ok (S); with `opt.select` writes the selected configuration into `selected (n)`.
// Restart draws come from a generator seeded with `stream` (a solve reproduces exactly for a given stream).
Selected solve_candidates(const ChainView& c, const double* lower, const double* upper, double* theta, int S,
                          const Pose& target, const PipelineOptions& opt, std::uint64_t stream, double* ep,
                          double* eo, bool* ok, double* selected);
// The same with the caller's buffers.
Selected solve_candidates(const ChainView& c, const double* lower, const double* upper, double* theta, int S,
                          const Pose& target, const PipelineOptions& opt, std::uint64_t stream, double* ep,
                          double* eo, bool* ok, double* selected, PipelineScratch& scratch);

}  // namespace morphik
