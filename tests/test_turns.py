"""`morphik.bench.turns.taking_turns`: the warm-up, the alternating order and the first round's results."""
import pytest

from morphik.bench.turns import taking_turns


def test_calls_warm_up_then_alternate_and_keep_the_first_rounds_results():
    log = []

    def call(name):
        def f():
            log.append(name)
            return (name, len(log))
        return f

    times, first = taking_turns({"a": call("a"), "b": call("b"), "c": call("c")}, rounds=3)
    assert log == ["a", "b", "c",  # warm-up
                   "a", "b", "c", "c", "b", "a", "a", "b", "c"]
    assert first == {"a": ("a", 4), "b": ("b", 5), "c": ("c", 6)}
    assert {k: len(v) for k, v in times.items()} == {"a": 3, "b": 3, "c": 3}
    assert all(t >= 0 for v in times.values() for t in v)


def test_times_measure_the_call():
    import time

    times, _ = taking_turns({"slow": lambda: time.sleep(0.02), "fast": lambda: None}, rounds=2)
    assert min(times["slow"]) >= 0.02 > max(times["fast"])


def test_no_rounds_is_an_error():
    with pytest.raises(ValueError, match="rounds"):
        taking_turns({"a": lambda: None}, rounds=0)
