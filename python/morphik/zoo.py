"""`morphik.zoo`, the procedural robot zoo under its first name: users and the acceptance checks call
`morphik.zoo.generate(...)`. The code is `morphik.robots.zoo`; this module only hands its names on."""
from .robots.zoo import *  # noqa: F401,F403
from .robots.zoo import __all__  # noqa: F401
