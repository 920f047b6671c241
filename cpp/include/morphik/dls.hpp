// Damped least squares polishing of one configuration towards one target.
#pragma once
#include "morphik/types.hpp"

namespace morphik {

struct DLSOptions {
  int steps = 3;
  double damping = 0.05;  // lambda in dq = J^T (J J^T + lambda^2 I)^-1 W e
  double pos_weight = 1.0;
  double rot_weight = 1.0;
  // Adaptive damping: lambda^2 is scaled by min(1, |e| / kAdaptiveRef) so that damping fades as the error
  // vanishes (Levenberg-Marquardt style): the first steps behave like plain DLS, the last ones converge
  // quadratically like Gauss-Newton.
  bool adaptive = true;
};

constexpr double kAdaptiveRef = 0.1;

// Polishes q (n, in place) towards `target`, clamping to [lower, upper] after every step. Writes the position
// and orientation error norms before each step and after the last into pos_err / rot_err (steps + 1 each).
void dls(const ChainView& c, const double* lower, const double* upper, double* q, const Pose& target,
         const DLSOptions& opt, double* pos_err, double* rot_err);

}  // namespace morphik
