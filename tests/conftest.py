"""Test-wide settings: one torch thread (the suite's tensors are small, and torch's thread pool stalls badly
when another process holds a core, as on shared CI machines), and the hypothesis profiles: `default` keeps the
property tests fast; `ci`, selected by the environment variable CI=true (as `.ci/run` sets), runs at least
10,000 examples of every property test that does not fix its own count. HYPOTHESIS_PROFILE overrides both.

The whole run writes its caches (morphik's robots and fine-tuned weights, matplotlib's font cache, hypothesis'
example database) under one temporary folder, removed at the end: the tests never touch the user's real
`~/.cache` nor leave a `.hypothesis` folder; pytest's own cache is off (`-p no:cacheprovider` in pyproject)."""
import atexit
import os
import shutil
import tempfile

_TMP = tempfile.mkdtemp(prefix="morphik-tests-")
os.environ["MORPHIK_CACHE_DIR"] = os.path.join(_TMP, "cache")   # before any test imports morphik
os.environ["MPLCONFIGDIR"] = os.path.join(_TMP, "matplotlib")
os.environ["HYPOTHESIS_STORAGE_DIRECTORY"] = os.path.join(_TMP, "hypothesis")
atexit.register(shutil.rmtree, _TMP, ignore_errors=True)

import torch  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402
from hypothesis.database import DirectoryBasedExampleDatabase  # noqa: E402

_EXAMPLES = DirectoryBasedExampleDatabase(os.path.join(_TMP, "hypothesis"))  # not ./.hypothesis in the checkout

torch.set_num_threads(1)

settings.register_profile("default", max_examples=200, deadline=None, database=_EXAMPLES)
settings.register_profile("ci", max_examples=10_000, deadline=None, print_blob=True, database=_EXAMPLES,
                          suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE")
                      or ("ci" if os.environ.get("CI", "").lower() == "true" else "default"))
