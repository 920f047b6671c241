"""Many robots: the real-robot catalogue (`real`: `morphik.robots.get("panda")`), the procedural zoo of
generated chains (`zoo`) and the paper's dataset metrics (`metrics`).

The catalogue's public names are re-exported here, so `morphik.robots.get(...)` and `morphik.robots.names()`
read as before.
"""
from .real import (WRIST2, RobotDataNotFound, RobotEntry, UnknownRobot, catalogue, example_robot_data_dir, get,
                        manifest_path, names, outward_last_axis, read_manifest, resolve, wrist2_urdf, write_manifest)

__all__ = ["RobotEntry", "catalogue", "get", "names", "example_robot_data_dir", "manifest_path",
           "RobotDataNotFound", "UnknownRobot", "WRIST2", "wrist2_urdf", "outward_last_axis", "write_manifest",
           "read_manifest", "resolve"]
