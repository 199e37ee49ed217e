"""robot_agent.catchup.PeerWait: the wait for peers' paths, its bound and the catch-up
query's schedule (pure state; the query over Zenoh is in tests/test_distributed.py)."""

from __future__ import annotations

import pytest

from fleet_robot_agent.catchup import QUERY_AFTER, PeerWait


def test_asks_once_a_plan_after_the_query_delay():
    w = PeerWait(5.0)
    w.restart(True, 100.0)
    assert not w.ask(0, [0], 100.0 + QUERY_AFTER / 2)  # too early
    assert w.ask(0, [0], 100.0 + QUERY_AFTER)
    assert not w.ask(0, [0], 101.0 + QUERY_AFTER)  # once for plan 0
    w.restart(True, 110.0)
    assert not w.ask(0, [1], 120.0)  # still plan 0
    assert w.ask(1, [1], 120.0)  # the next plan asks again
    assert not w.ask(2, [], 130.0)  # nothing lacked: nothing to ask


def test_not_waiting_never_asks_and_the_bound_is_on_silence():
    w = PeerWait(3.0)
    w.update(False, 0.0)
    assert not w.ask(0, [0], 10.0) and not w.over(10.0) and w.waited(10.0) == 0.0
    w.update(True, 10.0)
    w.update(True, 12.0)  # still the wait that began at 10
    assert w.waited(12.0) == pytest.approx(2.0) and not w.over(12.9) and w.over(13.1)
    w.restart(True, 13.0)  # a peer's path came: the bound counts from it
    assert not w.over(15.9) and w.over(16.1)
    w.update(False, 17.0)
    assert w.since is None


@pytest.mark.parametrize("limit", [0.2, 5.0])
def test_the_loop_wakes_for_the_query_and_for_the_bound(limit):
    w = PeerWait(limit)
    assert w.deadline(0.0, 0.2) == 0.2  # not waiting: the loop's own wait
    w.restart(True, 0.0)
    first = min(QUERY_AFTER, limit / 2)
    assert w.deadline(0.0, 10.0) == pytest.approx(first + 1e-3)
    assert w.deadline(first + 0.01, 10.0) == pytest.approx(limit - first - 0.01 + 1e-3)
    assert w.deadline(limit + 1.0, 10.0) == 0.0


def test_answers_the_paths_of_its_latest_plan_only():
    w = PeerWait(5.0)
    w.sent(0, 0, b"p0l0")
    w.sent(0, 1, b"p0l1")
    before = w.mine
    assert sorted(w.answer()) == [b"p0l0", b"p0l1"]
    w.sent(1, 0, b"p1l0")
    assert w.answer() == [b"p1l0"]
    assert sorted(before.values()) == [b"p0l0", b"p0l1"]  # replaced, not mutated (Zenoh's thread may hold it)
    w.sent(0, 2, b"old")  # a late path of an older plan is not answered
    w.sent(1, 0, b"p1l0-revised")
    assert w.answer() == [b"p1l0-revised"]
