"""`model.threads.numba_threads`: numba's thread count for a block, restored after it (also on an error)."""

from __future__ import annotations

import numba
import pytest

from mill_ident.model.threads import numba_threads, thread_limit


@pytest.fixture
def two_counts():
    """(the count before the test, another count) on a pool of at least 2 threads; the count is restored."""
    if thread_limit() < 2:
        pytest.skip("numba's pool has one thread: no other count to set")
    before = numba.get_num_threads()
    yield before, 1 if before != 1 else 2
    numba.set_num_threads(before)


def test_the_block_runs_on_the_count_and_the_caller_gets_its_own_back(two_counts):
    before, other = two_counts
    with numba_threads(other) as inside:
        assert inside == other == numba.get_num_threads()
    assert numba.get_num_threads() == before


def test_the_count_is_restored_when_the_block_raises(two_counts):
    before, other = two_counts
    with pytest.raises(RuntimeError, match="^inside$"):
        with numba_threads(other):
            assert numba.get_num_threads() == other
            raise RuntimeError("inside")
    assert numba.get_num_threads() == before


def test_none_keeps_the_count_and_undoes_a_change_inside(two_counts):
    before, other = two_counts
    with numba_threads(None) as inside:
        assert inside == before
        numba.set_num_threads(other)
    assert numba.get_num_threads() == before


def test_a_count_beyond_the_pool_is_refused_before_the_block(two_counts):
    before, _ = two_counts
    ran = []
    with pytest.raises(ValueError):
        with numba_threads(thread_limit() + 1):
            ran.append(True)
    assert ran == [] and numba.get_num_threads() == before
