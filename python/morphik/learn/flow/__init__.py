"""Flow matching, in the pieces `facebookresearch/flow_matching` keeps apart.

- `path`: what gets interpolated, `sample_path(x_0, x_1, t) -> PathSample` (the linear / conditional-OT path);
- `integrator`: how a velocity field is integrated from the source to the target, `euler(velocity, x_0, steps)`.

The loss that trains the velocity field is `morphik.learn.training.loss`. Names follow the maths: `x_0` is the
source (Gaussian noise), `x_1` the data (normalised joint values), `t` in [0, 1].
"""
from .integrator import euler
from .path import PathSample, sample_path

__all__ = ["PathSample", "sample_path", "euler"]
