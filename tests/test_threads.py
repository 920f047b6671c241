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
