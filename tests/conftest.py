"""Test-wide settings: one torch thread (the suite's tensors are small, and torch's thread pool stalls badly
when another process holds a core, as on shared CI machines), and the hypothesis profiles: `default` keeps the
property tests fast; `ci`, selected by the environment variable CI=true (as `.ci/run` sets), runs at least
10,000 examples of every property test that does not fix its own count. HYPOTHESIS_PROFILE overrides both."""
import os

import torch
from hypothesis import HealthCheck, settings

torch.set_num_threads(1)

settings.register_profile("default", max_examples=200, deadline=None)
settings.register_profile("ci", max_examples=10_000, deadline=None, print_blob=True,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE")
                      or ("ci" if os.environ.get("CI", "").lower() == "true" else "default"))
