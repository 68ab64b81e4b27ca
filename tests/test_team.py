"""The worker team that runs the kernels' shares of rows (escort_env.core.compiled.team)."""

import multiprocessing
import threading

import numpy as np
import pytest

from escort_env.core import compiled
from escort_env.core.compiled import rows
from escort_env.core.compiled.team import Team, cycles_per_us

pytestmark = pytest.mark.skipif(not compiled.available(), reason="needs numba")


def _fill(lo, hi, out, value):
    out[lo:hi] = value + np.arange(lo, hi)


@pytest.mark.parametrize("spin_us", [0.0, 200.0])
def test_team_runs_every_share_once(spin_us):
    team = Team(2, spin_us=spin_us, wait_us=spin_us, rest_s=0.0)  # tiny shares: never rest
    assert team.polls == (spin_us > 0 and cycles_per_us() > 0)
    for k in range(200):  # many posts in a row: each one seen once, none lost
        out = np.full(30, -1.0)
        assert team.try_claim()
        try:
            team.run(_fill, [(0, 10), (10, 20), (20, 30)], (out, float(k)))
        finally:
            team.release()
        np.testing.assert_array_equal(out, k + np.arange(30.0))


def test_team_hands_a_workers_error_to_the_caller_and_goes_on():
    team = Team(1, spin_us=100.0, rest_s=0.0)

    def kernel(lo, hi, out):
        if lo > 0:
            raise ValueError(f"rows {lo}:{hi} are bad")
        out[lo:hi] = 1.0

    out = np.zeros(4)
    with pytest.raises(ValueError, match="rows 2:4 are bad"):
        team.run(kernel, [(0, 2), (2, 4)], (out,))
    team.run(_fill, [(0, 2), (2, 4)], (out, 0.0))  # the worker still serves
    np.testing.assert_array_equal(out, np.arange(4.0))


def test_a_second_caller_runs_its_rows_alone_while_the_team_is_taken():
    team = Team(1, spin_us=100.0, rest_s=0.0)
    assert team.try_claim()
    seen = []
    other = threading.Thread(target=lambda: seen.append(team.try_claim()))
    other.start()
    other.join()
    team.release()
    assert seen == [False]


def _split_in_child(queue):
    # a kernel large enough to be split, in a process forked after the parent used the team
    from escort_env.core.rules.predicates import target_inside_hull

    rng = np.random.default_rng(3)
    N = 2 * rows.PARALLEL_ROWS
    escorts, target = rng.normal(size=(N, 8, 3)), rng.normal(size=(N, 3)) * 0.5
    queue.put(target_inside_hull(escorts, target).tolist())


def test_a_forked_child_gets_its_own_team():
    if "fork" not in multiprocessing.get_all_start_methods():
        pytest.skip("no fork on this platform")
    from escort_env.core.rules.predicates import target_inside_hull

    rng = np.random.default_rng(3)
    N = 2 * rows.PARALLEL_ROWS
    escorts, target = rng.normal(size=(N, 8, 3)), rng.normal(size=(N, 3)) * 0.5
    expected = target_inside_hull(escorts, target).tolist()  # the parent's team exists now
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    child = context.Process(target=_split_in_child, args=(queue,))
    child.start()
    got = queue.get(timeout=60)
    child.join(timeout=60)
    assert child.exitcode == 0 and got == expected


def test_woken_ahead_of_work_the_workers_still_serve_every_post():
    import time

    team = Team(2, spin_us=50.0, rest_s=0.0)
    out = np.zeros(9)
    for k in range(20):
        team.expect()  # woken with nothing posted: they poll, time out and sleep again
        time.sleep(0.001 * (k % 3))
        team.run(_fill, [(0, 3), (3, 6), (6, 9)], (out, float(k)))
        np.testing.assert_array_equal(out, k + np.arange(9.0))


def _split_once(team: Team, share) -> bool:
    """One split of four rows over the caller and one worker; False (nothing run) while the team rests."""
    if not team.try_claim():
        return False
    try:
        team.run(share, [(0, 2), (2, 4)], (np.zeros(4),))
    finally:
        team.release()
    return True


def test_the_team_rests_while_its_splits_come_in_late_and_then_splits_again():
    """Workers that come late (descheduled by other work: here a share that sleeps) make a
    split slower than the caller alone; after a few such splits the team rests (``try_claim``
    says False: the caller runs its rows alone, as one thread does) for ``rest_s``, then splits
    again; prompt splits keep it splitting."""
    import time

    if cycles_per_us() <= 0:
        pytest.skip("no cycle counter: the team never polls")
    team = Team(1, spin_us=200.0, wait_us=200.0, rest_s=0.05)
    slow = [True]

    def share(lo, hi, out):  # 1 ms a share; the worker's 6 ms while it is "descheduled"
        time.sleep(0.006 if lo > 0 and slow[0] else 0.001)
        out[lo:hi] = 1.0

    def split() -> bool:
        return _split_once(team, share)

    splits = 0
    while split():
        splits += 1
        assert splits < 50, "the team never rested"
    assert team.resting and team.rests == 1 and splits >= 3  # a stretch, not one slow split
    slow[0] = False
    assert not split()  # resting: the caller's alone
    time.sleep(0.06)
    assert all(split() for _ in range(20))  # split again, and prompt splits keep it splitting
    assert not team.resting and team.rests == 1
    team.close()


def test_a_machine_that_stays_busy_makes_the_rests_longer_and_a_quiet_one_short_again():
    """Each return from a rest costs a few late splits; sent back to rest within ``PROBATION``
    splits of waking, the team rests twice as long as the last time (up to ``REST_MAX_S``); a
    rest after a prompt stretch is ``rest_s`` again."""
    import time

    from escort_env.core.compiled.team import PROBATION

    if cycles_per_us() <= 0:
        pytest.skip("no cycle counter: the team never polls")
    team = Team(1, spin_us=200.0, wait_us=200.0, rest_s=0.02)
    slow = [True]

    def share(lo, hi, out):
        time.sleep(0.004 if lo > 0 and slow[0] else 0.0005)

    def split() -> bool:
        return _split_once(team, share)

    lengths = []
    for _ in range(4):  # late every time it wakes: rests of 0.02, 0.04, 0.08, 0.16 s
        while split():
            pass
        lengths.append(team.rest_length)
        time.sleep(team.rest_length + 0.005)
    assert lengths == pytest.approx([0.02, 0.04, 0.08, 0.16]) and team.rests == 4
    slow[0] = False
    for _ in range(PROBATION):  # a prompt stretch
        assert split()
    slow[0] = True
    while split():
        pass
    assert team.rest_length == pytest.approx(0.02) and team.rests == 5
    team.close()


def test_a_closed_team_stops_its_threads_and_takes_no_work():
    team = Team(2, spin_us=50.0, rest_s=0.0)
    out = np.zeros(9)
    team.run(_fill, [(0, 3), (3, 6), (6, 9)], (out, 1.0))
    team.close()
    assert not any(t.is_alive() for t in team._threads)
    assert not team.try_claim()
    team.close()  # twice is harmless


def test_one_team_per_process_even_when_threads_race_to_make_it(monkeypatch):
    monkeypatch.setattr(rows, "THREADS", 3)
    rows.close_team()
    made = []
    barrier = threading.Barrier(8)

    def first_use():
        barrier.wait()
        made.append(rows._workers())

    threads = [threading.Thread(target=first_use) for _ in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len({id(team) for team in made}) == 1 and made[0].size == 2
    rows.close_team()
    assert rows._team is None and not any(t.is_alive() for t in made[0]._threads)
