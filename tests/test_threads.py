"""The one thread helper (morphik._threads): torch and C++ thread counts for a block, restored after."""
import pytest
import torch

from morphik import _core
from morphik._threads import get_threads, set_threads, threads


@pytest.fixture(autouse=True)
def restore():
    old = get_threads()
    yield
    torch.set_num_threads(old[0])
    _core.set_num_threads(old[1])


def test_threads_sets_both_and_restores():
    """Inside `threads(n)` torch and the C++ core run n threads; the old counts come back, also after an error."""
    torch.set_num_threads(2)
    _core.set_num_threads(2)
    with threads(1):
        assert get_threads() == (1, 1)
    assert get_threads() == (2, 2)
    with pytest.raises(KeyError):
        with threads(1):
            raise KeyError("x")
    assert get_threads() == (2, 2)


def test_threads_none_or_zero_leaves_settings_and_core_false_leaves_cpp():
    """n None or 0 changes nothing; core=False sets torch only."""
    torch.set_num_threads(2)
    _core.set_num_threads(2)
    for n in (None, 0):
        with threads(n):
            assert get_threads() == (2, 2)
    with threads(1, core=False):
        assert get_threads() == (1, 2)
    assert set_threads(1) == (2, 2) and get_threads() == (1, 1)


def test_core_thread_pool_gives_the_serial_answer_under_concurrent_callers():
    """The C++ pool (parallel_for) returns exactly the single-thread result for batch DLS with early stop
    (uneven work per item), also when Python threads call it at once (a busy pool runs the call serially) and
    after the thread count changes."""
    import threading

    import numpy as np

    from morphik import _core
    from morphik.robots import zoo

    rng = np.random.default_rng(0)
    c = zoo.generate(7, 1)[0]
    q0 = c.random_q(3000, rng)
    T = c.fk(c.random_q(3000, rng))
    args = (c.w, c.p, c.M, c.lower, c.upper, q0, T, 12, 0.05, 1.0, 1.0, True)
    kw = dict(pos_tol=1e-4, rot_tol=1e-3, return_steps=True)
    old = _core.get_num_threads()
    try:
        _core.set_num_threads(1)
        serial = _core.dls(*args, **kw)
        assert len(set(serial[3].tolist())) > 3  # uneven work
        for n in (2, 3, 2):
            _core.set_num_threads(n)
            out = {}

            def call(k):
                out[k] = _core.dls(*args, **kw)
            threads = [threading.Thread(target=call, args=(k,)) for k in range(4)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            for k in range(4):
                for a, b in zip(serial, out[k]):
                    np.testing.assert_array_equal(a, b)
    finally:
        _core.set_num_threads(old)


def _dls_in_child(queue):
    import numpy as np

    from morphik import _core
    from morphik.robots import zoo

    c = zoo.generate(6, 1)[0]
    rng = np.random.default_rng(1)
    q0, T = c.random_q(2000, rng), c.fk(c.random_q(2000, rng))
    _core.set_num_threads(2)
    queue.put(_core.dls(c.w, c.p, c.M, c.lower, c.upper, q0, T, 6)[0].sum())


def test_core_thread_pool_works_in_a_forked_child():
    """A process forked after the pool started (multiprocessing's fork) builds its own pool instead of waiting
    on workers that did not survive the fork."""
    import multiprocessing as mp

    import numpy as np

    from morphik import _core
    from morphik.robots import zoo

    c = zoo.generate(6, 1)[0]
    rng = np.random.default_rng(1)
    q0, T = c.random_q(2000, rng), c.fk(c.random_q(2000, rng))
    old = _core.get_num_threads()
    _core.set_num_threads(2)
    try:
        here = _core.dls(c.w, c.p, c.M, c.lower, c.upper, q0, T, 6)[0].sum()  # the pool is running now
        ctx = mp.get_context("fork")
        queue = ctx.Queue()
        p = ctx.Process(target=_dls_in_child, args=(queue,))
        p.start()
        got = queue.get(timeout=60)
        p.join(timeout=60)
        assert p.exitcode == 0 and got == here
    finally:
        _core.set_num_threads(old)
