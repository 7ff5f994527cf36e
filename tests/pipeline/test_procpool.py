"""The pipeline's process pool: clean signals in children, no wait for ever, results in order."""

from __future__ import annotations

import os
import signal
import threading
import time

import pytest

from embroform import procpool
from embroform.errors import Cancelled
from embroform.layout import prepare
from embroform.layout.anneal import Schedule, anneal_trees
from embroform.params import Params
from embroform.procpool import ProcessDied, ProcessPool
from embroform.progress import NEVER, CancelToken
from tests.jobs.jobfakes import alive
from tests.layout.layout_shapes import box

pytestmark = pytest.mark.timeout(120)


def _signal_state(_item):
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    return (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT),
            sorted(int(s) for s in blocked if s in (signal.SIGTERM, signal.SIGINT)))


def _square_or_fail(x):
    if x == 3:
        raise ValueError("three is refused")
    time.sleep(0.01 * (5 - x))  # later items finish first
    return x * x


def _sleep(seconds):
    time.sleep(seconds)
    return seconds


@pytest.fixture
def worker_like_handlers():
    """The parent as a worker is: its own SIGTERM/SIGINT handlers, and the signals blocked at times."""
    def flag(signum, frame):
        pass

    old = {s: signal.signal(s, flag) for s in (signal.SIGTERM, signal.SIGINT)}
    yield
    for s, h in old.items():
        signal.signal(s, h)


def test_children_start_with_default_signals_unblocked(worker_like_handlers):
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
    try:
        with ProcessPool(_signal_state, 2) as pool:
            states = pool.map([0, 1, 2, 3], cancel=NEVER)
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
    assert states == [(signal.SIG_DFL, signal.SIG_DFL, [])] * 4


def test_results_in_item_order_and_a_childs_error_is_raised_with_its_traceback():
    with ProcessPool(_square_or_fail, 2) as pool:
        assert pool.map([0, 1, 2, 4], cancel=NEVER) == [0, 1, 4, 16]
        with pytest.raises(ValueError, match="three is refused") as info:
            pool.map([1, 3], cancel=NEVER)
    assert any("_square_or_fail" in note for note in info.value.__notes__)
    assert procpool.live_children() == []


def test_cancel_stops_the_children_within_the_bound():
    token = CancelToken()
    threading.Timer(0.3, token.cancel, args=("stop now",)).start()
    t0 = time.monotonic()
    with pytest.raises(Cancelled, match="stop now"), ProcessPool(_sleep, 2) as pool:
        pool.map([60.0, 60.0, 60.0], cancel=token)
    assert time.monotonic() - t0 < 10
    assert procpool.live_children() == []


def _kill_a_child_when_busy(after_s: float) -> threading.Thread:
    def run():
        end = time.monotonic() + 60
        while not procpool.live_children() and time.monotonic() < end:
            time.sleep(0.01)
        time.sleep(after_s)
        os.kill(procpool.live_children()[0].pid, signal.SIGKILL)

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return t


def test_a_killed_child_raises_instead_of_waiting_for_ever():
    _kill_a_child_when_busy(0.3)
    with pytest.raises(ProcessDied, match="signal SIGKILL") as info, ProcessPool(_sleep, 2) as pool:
        pool.map([60.0, 60.0], cancel=NEVER)
    assert info.value.exitcode == -signal.SIGKILL
    assert procpool.live_children() == []


def test_sigkill_of_an_annealing_child_makes_anneal_trees_raise():
    mesh, _labels, flat, graph = box((1.0, 1.5, 2.0), cells=3)
    params = Params().replace(layout={"spanning_trees": 4, "anneal_max_iter": 200_000, "anneal_patience": 200_000})
    prep = prepare(flat, graph, mesh, params)
    lp = params.layout
    schedule = Schedule(lp.anneal_t0, lp.anneal_cooling, lp.anneal_max_iter, lp.anneal_patience)
    _kill_a_child_when_busy(0.5)
    t0 = time.monotonic()
    with pytest.raises(ProcessDied, match="embroform-anneal"):
        anneal_trees(prep.problem, prep.trees, prep.seeds, schedule, workers=2,
                     progress=lambda *a: None, cancel=CancelToken())
    assert time.monotonic() - t0 < 60
    assert procpool.live_children() == []


def _pool_then_wait(pids_file: str) -> None:
    with ProcessPool(_sleep, 2) as pool:
        with open(pids_file, "w") as fh:
            fh.write(" ".join(str(p.pid) for p in procpool.live_children()))
        pool.map([60.0, 60.0], cancel=NEVER)


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="reads /proc")
def test_children_exit_when_their_parent_is_killed(tmp_path):
    pids_file = tmp_path / "pids"
    parent = procpool.start_process(_pool_then_wait, (str(pids_file),), name="pool-parent", daemon=False)
    end = time.monotonic() + 30
    while not (pids_file.exists() and pids_file.read_text()) and time.monotonic() < end:
        time.sleep(0.02)
    children = [int(p) for p in pids_file.read_text().split()]
    os.kill(parent.pid, signal.SIGKILL)
    parent.join(5)
    end = time.monotonic() + 10
    while any(alive(p) for p in children) and time.monotonic() < end:
        time.sleep(0.05)
    assert not any(alive(p) for p in children)
    procpool.reap([parent])
