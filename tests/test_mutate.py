"""scripts/mutate.py's fault list stays applicable: every fault's text occurs exactly once in today's source, and
the tests it names as written for it exist (the script itself, which builds and runs the suite per fault, runs
on demand: results/mutation.md)."""
import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def mutate():
    spec = importlib.util.spec_from_file_location("mutate_script", ROOT / "scripts" / "mutate.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    yield module
    del sys.modules[spec.name]


def test_every_fault_applies_to_the_source_and_names_existing_tests(mutate):
    """At least 15 faults with distinct names; each replaces text found exactly once, by different text; each
    names at least one test file (and function, where it names one) that exists."""
    faults = mutate.FAULTS
    assert len(faults) >= 15 and len({f.name for f in faults}) == len(faults)
    for f in faults:
        mutate.check(f, (ROOT / f.path).read_text())
        assert f.new != f.old and f.expect, f.name
        for prefix in f.expect:
            file, _, func = prefix.partition("::")
            text = (ROOT / file).read_text()
            if func:
                assert re.search(rf"^def {re.escape(func)}", text, re.M), f"{f.name}: no {prefix}"
    for path in mutate.DEFAULT_TESTS:
        assert (ROOT / path).is_file(), path


def test_the_default_selection_runs_every_fault_s_own_tests(mutate):
    """A full run without --tests runs, besides the default subset, every file that a fault names as written for
    it: otherwise that fault would read as missed though its test never ran (distillation, int8 accuracy)."""
    selection = mutate.default_selection(mutate.FAULTS)
    assert selection[:len(mutate.DEFAULT_TESTS)] == mutate.DEFAULT_TESTS
    for f in mutate.FAULTS:
        for prefix in f.expect:
            assert prefix.split("::")[0] in selection, f.name
    one = [f for f in mutate.FAULTS if f.name == "exact_mask_ignored"]
    assert "tests/test_distill.py" in mutate.default_selection(one)
