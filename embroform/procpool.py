"""Child processes that start clean and a small pool whose every wait is bounded.

Every process the pipeline starts goes through :func:`start_process`:

- it starts with the default dispositions of SIGTERM and SIGINT, unblocked,
  whatever handlers the parent installed: the parent blocks both signals
  around the fork, the child resets them to ``SIG_DFL`` and only then
  unblocks them, so no signal can reach an inherited handler in between;
- it dies with its parent (``PR_SET_PDEATHSIG`` on Linux; pool children also
  look at ``os.getppid()`` while they wait for work);
- it is kept in a registry of this process's live children
  (:func:`live_children`, :func:`kill_children`).

:class:`ProcessPool` runs one function over a list of items in a few such
children: each child gets its items through its own pipe, the parent waits on
the result pipes and the children's sentinels together (a child that dies
without answering raises :class:`ProcessDied` naming its exit code), looks at
the cancel token every :data:`POLL_S`, and never joins without a timeout
(stop message, join, terminate, join, kill). Results come back in item order,
so a pool gives the same answer as a loop.

Pure multiprocessing: no devices, no database, no user interface.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import pickle
import signal
import sys
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection, wait
from multiprocessing.process import BaseProcess
from typing import Any

from .errors import Cancelled, StageError
from .progress import CancelToken

START_METHOD = "fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn"
"""fork where the platform has it: children start at once and need no importable ``__main__``."""

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)

POLL_S = 0.05
"""Seconds between the pool's looks at the cancel token while it waits for results."""

PARENT_POLL_S = 0.2
"""Seconds between an idle pool child's looks at whether its parent still lives."""

JOIN_S = 1.0
"""Longest wait for a child at each step of stopping it (after the stop message, SIGTERM, SIGKILL)."""

_PR_SET_PDEATHSIG = 1

_LIVE: dict[int, BaseProcess] = {}


class ProcessDied(StageError):
    """A child process ended before it returned its result (killed, out of memory, crashed).

    Attributes
    ----------
    exitcode : int
        The child's exit code; negative: the number of the signal that ended it.
    """

    def __init__(self, name: str, pid: int | None, exitcode: int | None) -> None:
        self.exitcode = -1 if exitcode is None else int(exitcode)
        super().__init__(
            f"The process {name} (pid {pid}) ended with {describe_exit(exitcode)} before it returned its result.",
            "Nothing it computed is used; running the computation again is safe. A process killed by SIGKILL "
            "is often the work of the system's out-of-memory killer.",
        )


def describe_exit(exitcode: int | None) -> str:
    """``exit code 3``, ``signal SIGKILL`` (multiprocessing's negative codes) or ``no exit code``."""
    if exitcode is None:
        return "no exit code"
    if exitcode < 0:
        try:
            return f"signal {signal.Signals(-exitcode).name}"
        except ValueError:
            return f"signal {-exitcode}"
    return f"exit code {exitcode}"


def default_workers() -> int:
    """Worker processes for a stage's parallel parts: the usable cores, at most 2."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    return max(1, min(2, cores))


def context() -> Any:
    """The multiprocessing context of :data:`START_METHOD`."""
    return multiprocessing.get_context(START_METHOD)


def _die_with_parent(parent_pid: int) -> None:
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGKILL))
    if os.getppid() != parent_pid:  # the parent died before the line above took effect
        os._exit(1)


def _bootstrap(parent_pid: int, target: Callable[..., Any], args: tuple) -> None:
    # The stop signals arrive blocked (start_process): reset, then unblock.
    for sig in STOP_SIGNALS:
        signal.signal(sig, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    _LIVE.clear()  # the parent's other children are not this process's
    _die_with_parent(parent_pid)
    target(*args)


def start_process(target: Callable[..., Any], args: tuple = (), *, name: str, daemon: bool = True) -> BaseProcess:
    """Start ``target(*args)`` in a child with default stop signals that dies with this process.

    Parameters
    ----------
    target : callable
        With the spawn start method it and ``args`` must be picklable.
    name : str
        The process's name (in error messages and ``ps``).
    daemon : bool
        A daemonic child may not start children of its own.

    Returns
    -------
    multiprocessing.process.BaseProcess
        Started and registered in :func:`live_children`.
    """
    proc = context().Process(target=_bootstrap, args=(os.getpid(), target, args), name=name, daemon=daemon)
    old = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        proc.start()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
    _LIVE[proc.pid] = proc
    return proc


def live_children() -> list[BaseProcess]:
    """Children started by :func:`start_process` in this process that have not been reaped."""
    return [p for p in _LIVE.values() if p.exitcode is None]


def reap(procs: Sequence[BaseProcess], *, polite: bool = False) -> None:
    """End ``procs`` within a few :data:`JOIN_S`: wait (if ``polite``), SIGTERM, wait, SIGKILL, wait."""
    steps: list[Callable[[BaseProcess], None] | None] = [None] if polite else []
    steps += [BaseProcess.terminate, BaseProcess.kill]
    for step in steps:
        alive = [p for p in procs if p.exitcode is None]
        if not alive:
            break
        for p in alive if step is not None else ():
            step(p)
        deadline = time.monotonic() + JOIN_S
        for p in alive:
            p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.exitcode is not None:
            _LIVE.pop(p.pid, None)


def kill_children() -> None:
    """SIGKILL every live child of this process (a hard stop) and reap them."""
    for p in live_children():
        p.kill()
    reap(live_children())


# ------------------------------------------------------------------------- pool


def _portable(exc: BaseException) -> BaseException:
    """``exc`` if it survives pickling, else a RuntimeError with its type and text."""
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # noqa: BLE001 - any exception type may refuse to pickle in its own way
        return RuntimeError(f"{type(exc).__name__}: {exc}")
    return exc


def _serve(conn: Connection, fn: Callable[[Any], Any], parent_pid: int) -> None:
    """A pool child's loop: ``(index, item)`` in, ``(index, ok, value, traceback)`` out; ``None`` stops it."""
    while True:
        while not conn.poll(PARENT_POLL_S):
            if os.getppid() != parent_pid:
                return
        try:
            message = conn.recv()
        except EOFError:
            return
        if message is None:
            return
        index, item = message
        try:
            reply = (index, True, fn(item), "")
        except Exception as exc:  # noqa: BLE001 - handed to the parent, which raises it
            reply = (index, False, _portable(exc), traceback.format_exc())
        try:
            conn.send(reply)
        except OSError:  # the parent is gone
            return


class ProcessPool:
    """``workers`` children that each apply ``fn`` to the items they are handed.

    Use as a context manager; leaving it stops every child within a few
    :data:`JOIN_S`, whatever happened.

    Parameters
    ----------
    fn : callable
        ``fn(item) -> result``; with the spawn start method it must be picklable.
    workers : int
    name : str
        Prefix of the children's names.
    """

    def __init__(self, fn: Callable[[Any], Any], workers: int, *, name: str = "embroform-pool") -> None:
        self.fn, self.workers, self.name = fn, max(1, int(workers)), name
        self._procs: list[BaseProcess] = []
        self._conns: list[Connection] = []

    def __enter__(self) -> ProcessPool:
        for i in range(self.workers):
            mine, theirs = context().Pipe(duplex=True)
            proc = start_process(_serve, (theirs, self.fn, os.getpid()), name=f"{self.name}-{i}")
            theirs.close()
            self._procs.append(proc)
            self._conns.append(mine)
        return self

    def __exit__(self, *exc: object) -> None:
        for conn in self._conns:
            try:
                conn.send(None)
            except OSError:
                pass  # that child is gone already
        reap(self._procs, polite=exc[0] is None)
        for conn in self._conns:
            conn.close()

    def map(
        self, items: Sequence[Any], *, cancel: CancelToken, on_result: Callable[[int, int], None] | None = None
    ) -> list[Any]:
        """``[fn(item) for item in items]``, computed in the children.

        Parameters
        ----------
        items : sequence
        cancel : CancelToken
            Looked at every :data:`POLL_S`.
        on_result : callable, optional
            ``on_result(done, total)`` after each result that arrives.

        Raises
        ------
        ProcessDied
            If a child ends before it answered.
        Cancelled
            If the token is set.
        Exception
            The exception ``fn`` raised in a child (its traceback in a note).
        """
        results: list[Any] = [None] * len(items)
        todo = deque(range(len(items)))
        idle = list(range(len(self._procs)))
        busy: dict[int, int] = {}
        done = 0
        while done < len(items):
            if cancel.cancelled:
                raise Cancelled(cancel.reason or "Cancelled by request.")
            while todo and idle:
                w = idle.pop()
                busy[w] = todo.popleft()
                self._send(w, (busy[w], items[busy[w]]))
            ready = wait([self._conns[w] for w in busy] + [p.sentinel for p in self._procs], timeout=POLL_S)
            for w in [w for w in busy if self._conns[w] in ready]:
                index, ok, value, text = self._receive(w)
                if not ok:
                    value.add_note(f"In the pool process {self._procs[w].name}:\n{text}")
                    raise value
                results[index] = value
                del busy[w]
                idle.append(w)
                done += 1
                if on_result is not None:
                    on_result(done, len(items))
            for p in self._procs:
                if p.sentinel in ready:
                    p.join(JOIN_S)
                    raise ProcessDied(p.name, p.pid, p.exitcode)
        return results

    def _send(self, w: int, message: Any) -> None:
        try:
            self._conns[w].send(message)
        except OSError as exc:
            proc = self._procs[w]
            proc.join(JOIN_S)
            raise ProcessDied(proc.name, proc.pid, proc.exitcode) from exc

    def _receive(self, w: int) -> tuple[int, bool, Any, str]:
        try:
            return self._conns[w].recv()
        except (EOFError, OSError) as exc:
            proc = self._procs[w]
            proc.join(JOIN_S)
            raise ProcessDied(proc.name, proc.pid, proc.exitcode) from exc
