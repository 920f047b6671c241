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


def test_times_measure_the_call(monkeypatch):
    """Each time is the clock's advance across that call alone (a fake clock: no timing in a unit test)."""
    import time

    clock = [0.0]
    monkeypatch.setattr(time, "perf_counter", lambda: clock[0])

    def advance(dt):
        def f():
            clock[0] += dt
        return f

    times, _ = taking_turns({"slow": advance(0.5), "fast": advance(0.125)}, rounds=2)  # binary fractions: exact sums
    assert times == {"slow": [0.5, 0.5], "fast": [0.125, 0.125]}


def test_no_rounds_is_an_error():
    with pytest.raises(ValueError, match="rounds"):
        taking_turns({"a": lambda: None}, rounds=0)
