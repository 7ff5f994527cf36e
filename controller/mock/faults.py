"""Fault injection for the mock machines.

A fault plan is passed to a mock's constructor; line counts refer to G-code
lines (not ``$`` commands) the simulator has received since it started, so a
test can aim at "line k of the job".
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class GrblFaults:
    """Faults the GRBL simulator can inject.

    Attributes
    ----------
    disconnect_after : int or None
        Drop the link right after acknowledging this many G-code lines (as an
        unplugged USB cable does). The controller keeps executing what it had
        queued, then goes idle.
    error_on_line : int or None
        Answer ``error:error_code`` to the k-th G-code line instead of running it.
    error_code : int
        Code for ``error_on_line`` (20: unsupported command).
    alarm_after : int or None
        Raise ``ALARM:alarm_code`` (default 1, hard limit) after this many lines:
        motion stops, the laser goes off, and GRBL waits for a reset.
    alarm_code : int
    stall_after : int or None
        After this many lines the controller goes mute: no ``ok``, no status
        reports, no banner (a hung USB bridge on the machine's transmit side).
        It still acts on what it receives.
    freeze_after : int or None
        After this many lines motion stops advancing while the controller goes
        on reporting ``Run`` at the same position and the laser stays on (a
        stuck motion controller). It still answers status queries, feed hold
        and reset.
    garbage_every : int or None
        After every n-th ``ok``, also send a line of noise.
    split_replies : bool
        Send replies three bytes at a time with short gaps, so the host reads
        partial lines.
    reply_latency : float
        Extra seconds before each reply is sent (a slow link or a busy bridge).
    """

    disconnect_after: int | None = None
    error_on_line: int | None = None
    error_code: int = 20
    alarm_after: int | None = None
    alarm_code: int = 1
    stall_after: int | None = None
    freeze_after: int | None = None
    garbage_every: int | None = None
    split_replies: bool = False
    reply_latency: float = 0.0


NO_FAULTS = GrblFaults()
