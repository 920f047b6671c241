// Damped least squares polishing of one configuration towards one target.
#pragma once
#include "morphik/types.hpp"

namespace morphik {

struct DLSOptions {
  int steps = 3;
  double damping = 0.05;  // lambda in dq = J^T (J J^T + lambda^2 I)^-1 W e
  // W = diag(pos_weight I3, rot_weight I3). A weight of 0 drops that part of the error from the step, from the
  // adaptive damping and from the early-stop test: weight 0 on orientation is a position-only target.
  double pos_weight = 1.0;
  double rot_weight = 1.0;
  // Adaptive damping: lambda^2 is scaled by min(1, |W e| / kAdaptiveRef) so that damping fades as the error
  // vanishes (Levenberg-Marquardt style): the first steps behave like plain DLS, the last ones converge
  // quadratically like Gauss-Newton.
  bool adaptive = true;
  // The adaptive scale's power: lambda^2 * min(1, |W e| / kAdaptiveRef)^adaptive_power. 2 fades the damping
  // faster near the solution (the final polish: near-singular solutions converge in a few steps, not dozens).
  double adaptive_power = 1.0;
  // Early stop: the sample stops stepping as soon as its position error is below pos_tol and its orientation
  // error below rot_tol (strictly; a part with weight 0 counts as met, a tolerance <= 0 is never met). With both
  // tolerances 0 (the default) every sample takes all `steps` steps. A start outside the limits is never
  // accepted as it is: it takes at least the one step that clamps it.
  double pos_tol = 0.0;
  double rot_tol = 0.0;
  // Active set: a joint at a limit whose step points out of the range is frozen for that step (its Jacobian
  // column dropped, the step solved again on the others), instead of being clamped after a step that counted
  // on it. Converges quadratically where the solution has joints at their limits (the final polish); off, the
  // step is the plain clamped DLS step.
  bool active_set = false;
};

constexpr double kAdaptiveRef = 0.1;

// Whether errors (ep, eo) meet the early-stop tolerances of `opt` (false when early stop is off).
bool dls_converged(const DLSOptions& opt, double ep, double eo);

// Polishes q (n, in place) towards `target`, clamping to [lower, upper] after every step (the result lies in
// [lower, upper] exactly). Writes the position and orientation error norms before each step and after the last
// into pos_err / rot_err (steps + 1 each); after an early stop the remaining entries repeat the final errors.
// Returns the number of steps taken (steps, or fewer after an early stop).
int dls(const ChainView& c, const double* lower, const double* upper, double* q, const Pose& target,
        const DLSOptions& opt, double* pos_err, double* rot_err);

}  // namespace morphik
