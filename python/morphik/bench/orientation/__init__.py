"""The orientation diagnosis of issue 18 (`results/orientation.md`), one module per question:

- `common`: robot groups, the prior's 16 draws as `Solver.solve` makes them, selection rules, both angle metrics;
- `metric`: what the paper's random-init row means (angle, init, selection);
- `wrist`: where the error lives (the last three joints re-solved for orientation alone; per-joint errors;
  the orientation a given joint-space imprecision costs);
- `signal`: how the training signal splits (gradient norms of the loss terms; the spread of the 16 draws);
- `capacity`: one real arm trained alone from the shipped weights, with and without the anchor.

`scripts/orientation_diagnosis.py` runs each part and prints its tables.
"""
from .common import SELECTIONS, Draws, RobotGroup, half_angle_deg, prior_draws, robot_group, select, uniform_draws

__all__ = ["SELECTIONS", "Draws", "RobotGroup", "half_angle_deg", "prior_draws", "robot_group", "select",
           "uniform_draws"]
