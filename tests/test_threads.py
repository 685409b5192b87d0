"""`model.threads.numba_threads`: numba's thread count for a block, restored after it (also on an error)."""

from __future__ import annotations

import dataclasses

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


def test_a_batch_job_runs_on_its_share_and_gives_the_count_back(two_counts, tmp_path):
    from mill_ident.batch.job import CampaignJob, run_job

    before, other = two_counts
    job = CampaignJob(name="gone", source=str(tmp_path / "nowhere"), work_dir=str(tmp_path / "work"), config=None,
                      validate_settings=None, numba_threads=other)
    outcome = run_job(job)  # fails at once, in "load"
    assert (outcome.status, outcome.stage, outcome.numba_threads) == ("failed", "load", other)
    assert numba.get_num_threads() == before
    capped = run_job(dataclasses.replace(job, numba_threads=thread_limit() + 5))
    assert capped.numba_threads == thread_limit() and numba.get_num_threads() == before
