"""service.budget.ByteBudget: builds share a byte budget; the rest wait in a bounded queue
or are told to retry (503 with Retry-After). Threads are synchronised with events."""

from __future__ import annotations

import threading

import pytest

from service.budget import ByteBudget
from service.errors import UnavailableError
from tests.support.server import wait_for


def _hold(
    budget: ByteBudget, nbytes: int, entered: threading.Event, release: threading.Event
) -> None:
    with budget.reserve(nbytes, "a build"):
        entered.set()
        release.wait(10)


def test_builds_within_the_budget_run_together_the_rest_wait() -> None:
    budget = ByteBudget(100, max_waiting=4, wait_seconds=10)
    a_in, b_in, c_in, release = (threading.Event() for _ in range(4))
    a = threading.Thread(target=_hold, args=(budget, 60, a_in, release))
    b = threading.Thread(target=_hold, args=(budget, 40, b_in, release))
    a.start(), b.start()
    assert a_in.wait(5) and b_in.wait(5) and budget.used == 100  # both fit: together
    c_release = threading.Event()
    c = threading.Thread(target=_hold, args=(budget, 30, c_in, c_release))
    c.start()
    # c is queued behind the full budget (bounded: a c that never queues fails, not hangs)
    wait_for(lambda: budget.waiting == 1, 10, "the third build to queue", 0.01)
    assert not c_in.is_set()
    release.set()
    a.join(5), b.join(5)
    assert c_in.wait(5)  # and runs once room is made
    c_release.set()
    c.join(5)
    assert budget.used == 0 and budget.peak == 100


def test_full_queue_and_long_wait_are_503_with_retry_after() -> None:
    budget = ByteBudget(100, max_waiting=0, wait_seconds=0.05)
    entered, release = threading.Event(), threading.Event()
    holder = threading.Thread(target=_hold, args=(budget, 100, entered, release))
    holder.start()
    assert entered.wait(5)
    with pytest.raises(UnavailableError) as full, budget.reserve(1, "map 9x9"):
        pass
    assert "queue" in full.value.detail and full.value.retry_after == 1
    budget.max_waiting = 1
    with pytest.raises(UnavailableError) as slow, budget.reserve(1, "map 9x9"):
        pass
    assert "within 0.05 s" in slow.value.detail
    release.set()
    holder.join(5)
    with budget.reserve(10**9, "a huge build"):  # larger than the budget: runs alone
        assert budget.used == 10**9
