"""Sending a checked :class:`~calli.robot.motion.MotionPlan` to the arm, stroke by stroke.

Clears alarms, sets speeds from the calibration, queues PTP/CP commands (polling alarms every
8 commands, so an alarm stops the queueing within 8), waits on queue indices while polling
alarms, records progress in the journal, and on Ctrl-C, an alarm or a stop request
force-stops the arm and lifts the pen.

Resuming trusts nothing it cannot check. A stroke counts as finished only when the journal
saw its last index reached, or when the robot reports, with no alarm raised, that it reached
the stroke's last queue index (and no later one) and stands where the stroke's lift ends.
Everything else — an alarm, a stop, a power cycle (indices restart), a controller whose queue
clear keeps or restarts its indices, a link lost mid-stroke — redraws the interrupted stroke
from its start with the pen lifted first. Redrawing a stroke along its own path adds no ink.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

from calli.errors import InputError, PortError, RobotError, UnreachableError
from calli.robot.motion import (
    MotionPlan,
    StrokeMotion,
    _dist,
    _segment,
    point_problem,
)

if TYPE_CHECKING:
    from calli.robot.client import DobotClient
from calli.robot.journal import Journal


@dataclass(frozen=True)
class Progress:
    """One step of :func:`execute`, for a progress bar per stroke."""

    stroke: int  # 0-based index in the plan's drawing
    strokes: int  # strokes in the plan
    sent: int  # commands of this stroke queued so far
    commands: int  # commands this stroke needs
    phase: str  # "skip" (already done), "send", "wait" (all queued), "done"
    glyph: int | None = None  # on a page: the stroke's glyph index


@dataclass(frozen=True)
class ExecuteReport:
    drawn: tuple[int, ...]  # strokes finished in this run
    skipped: tuple[int, ...]  # strokes a journal already had
    commands: int  # queued commands sent in this run
    elapsed_s: float
    stopped: bool  # should_stop asked for a stop; the pen was lifted
    resends: int  # requests the client had to send again (lost or corrupt replies)
    indices: dict[int, tuple[int, int]] = field(default_factory=dict)  # stroke → first, last


class _StopRequested(Exception):
    pass


#: Alarms are polled after every this many queued commands, so fewer than this many more are
#: queued after an alarm is raised (the queue is paused and then cleared, so they never run).
#: Each poll is one request: 8 costs an eighth of the link's rate.
ALARM_POLL_EVERY = 8
#: While settling an interrupted stroke, a robot whose index and pose have not moved for this
#: long is taken to have stopped.
STALL_S = 1.0


def execute(
    plan: MotionPlan,
    client: DobotClient,
    *,
    journal: Journal | None = None,
    resume: bool = False,
    home: bool = False,
    progress: Callable[[Progress], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    wait_timeout_s: float | None = None,
) -> ExecuteReport:
    """Send ``plan`` to the arm, stroke by stroke. See the module docstring.

    A fresh run clears the robot's queue; a resume first lets a robot still working through
    the interrupted stroke finish it (it may have, after a lost link), then clears the queue
    and redraws that stroke from its start unless the robot proves it finished. ``home``
    homes first (needed after power-up: the base encoder is incremental). ``should_stop()``
    is polled between commands; when it returns true the arm is stopped and the pen lifted,
    and the report says ``stopped``. KeyboardInterrupt does the same and is re-raised. Flow
    control (the queue's free space) is the client's.
    """
    if resume and journal is None:
        raise InputError("resuming needs the journal of the interrupted run")
    if resume:
        journal.verify(plan)
    t0, start_resends = time.monotonic(), client.resends
    done = set(journal.completed) if (journal is not None and resume) else set()
    drawn, sent_total, indices = [], 0, {}
    n = len(plan.strokes)
    current, sent, sent_all = None, [], False

    def report(stopped: bool) -> ExecuteReport:
        return ExecuteReport(
            tuple(drawn),
            tuple(sorted(done - set(drawn))),
            sent_total,
            time.monotonic() - t0,
            stopped,
            client.resends - start_resends,
            indices,
        )

    try:
        if resume:  # the alarms tell what happened: read them before clearing
            _settle_interrupted(plan, client, journal, done, wait_timeout_s)
        else:
            client.clear_alarms()
            client.clear_queue()
        _set_speeds(client, plan)
        client.start_queue()
        _lift_if_down(client, plan)  # before homing too: never drag the pen across the page
        if home:
            client.wait_for_index(client.home(), wait_timeout_s or 60.0)
        todo = [s for s in plan.strokes if s.index not in done]
        for s in plan.strokes:
            if s.index in done and progress:
                progress(Progress(s.index, n, 0, s.commands, "skip", s.glyph))
        if todo:
            _check_travel(client, plan, todo[0])
        for s in todo:
            current, sent, sent_all = s.index, [], False
            for send in _commands(client, plan, s):
                if should_stop is not None and should_stop():
                    raise _StopRequested
                sent.append(send())
                sent_total += 1
                if sent_total % ALARM_POLL_EVERY == 0:
                    client.check_alarms()
                if progress:
                    progress(Progress(s.index, n, len(sent), s.commands, "send", s.glyph))
            indices[s.index] = (sent[0], sent[-1])
            sent_all = True
            if journal is not None:
                journal.note_sent(s.index, sent, complete=True)
            if progress:
                progress(Progress(s.index, n, len(sent), s.commands, "wait", s.glyph))
            limit = wait_timeout_s or 10.0 + 4.0 * _stroke_s(plan, s)
            client.wait_for_index(sent[-1], limit)
            if journal is not None:
                journal.note_completed(s.index)
            drawn.append(s.index)
            done.add(s.index)
            current = None
            if progress:
                progress(Progress(s.index, n, len(sent), s.commands, "done", s.glyph))
    except _StopRequested:
        _note_partial(journal, current, sent, sent_all, stopped=True)
        _emergency_lift(client, plan)
        return report(stopped=True)
    except KeyboardInterrupt:
        _note_partial(journal, current, sent, sent_all, stopped=True)
        _emergency_lift(client, plan)
        raise
    except PortError:
        # The link is gone: send nothing more. The robot may still finish the stroke; the
        # resume asks it.
        _note_partial(journal, current, sent, sent_all, stopped=False)
        raise
    except RobotError:
        _note_partial(journal, current, sent, sent_all, stopped=True)
        _emergency_lift(client, plan)  # e.g. an alarm paused the queue with the pen down
        raise
    return report(stopped=False)


def _note_partial(
    journal: Journal | None, stroke: int | None, sent: list[int], sent_all: bool, stopped: bool
) -> None:
    """Record the indices of a stroke cut short while being sent (one whose every command
    was queued is already recorded as such, and stays so); ``stopped``: calli itself stopped
    the arm (alarm, Ctrl-C, a stop request), so the stroke is known to be unfinished."""
    if journal is None or stroke is None:
        return
    if not sent_all:
        journal.note_sent(stroke, sent, complete=False)
    if stopped:
        journal.note_unfinished(stroke)


def _stroke_s(plan: MotionPlan, s: StrokeMotion) -> float:
    return replace(plan, strokes=(s,)).estimate_s()


def _set_speeds(client: DobotClient, plan: MotionPlan) -> None:
    """The calibration's conservative limits, for point-to-point and continuous moves."""
    v, a = plan.speed_mm_s, plan.accel_mm_s2
    client.set_ptp_coordinate_params(v, a, 100.0, 100.0)
    client.set_ptp_common_params(100.0, 100.0)
    client.set_ptp_jump_params(plan.pen_up_mm - plan.touch_mm, plan.pen_up_mm)
    client.set_cp_params(a, v, a, False)


def _commands(client: DobotClient, plan: MotionPlan, s: StrokeMotion) -> Iterator[Callable]:
    """One callable per queued command of a stroke, each returning its queue index."""
    from calli.robot.commands import PTPMode

    def ptp(p) -> Callable[[], int]:
        return lambda: client.ptp(*(float(v) for v in p[:4]), mode=PTPMode.MOVL_XYZ)

    def cp(p) -> Callable[[], int]:
        return lambda: client.cp(float(p[0]), float(p[1]), float(p[2]), plan.speed_mm_s)

    yield ptp(s.approach_mm)
    yield ptp(s.points_mm[0])
    for p in s.points_mm[1:]:
        yield ptp(p) if s.turns_r else cp(p)
    yield ptp(s.lift_mm)


def _lift_if_down(client: DobotClient, plan: MotionPlan) -> None:
    """Lift the pen straight up if it is below pen-up height (e.g. after a disconnect)."""
    pose = client.get_pose()
    if pose.z_mm >= plan.pen_up_mm - 0.5:
        return
    up = (pose.x_mm, pose.y_mm, plan.pen_up_mm, pose.r_deg)
    why = point_problem(up, plan.workspace, plan.limits)
    if why:
        raise UnreachableError(f"lifting the pen from the arm's position: {why}")
    client.wait_for_index(client.ptp(*up), 30.0)


def _check_travel(client: DobotClient, plan: MotionPlan, first: StrokeMotion) -> None:
    """Check the straight travel from wherever the arm is to the first stroke's approach,
    which the plan could not know (home, or where an interrupted run left it)."""
    pose = client.get_pose()
    here = (pose.x_mm, pose.y_mm, pose.z_mm, pose.r_deg)
    for p in [*_segment(here, first.approach_mm), first.approach_mm]:
        why = point_problem(p, plan.workspace, plan.limits)
        if why:
            at = f"({p[0]:.1f}, {p[1]:.1f}, {p[2]:.1f}) mm"
            raise UnreachableError(
                f"pen-up travel from the arm's position to stroke {first.index + 1} at {at}: {why}"
            )


def _settle_interrupted(
    plan: MotionPlan, client: DobotClient, journal: Journal, done: set, timeout_s: float | None
) -> None:
    """Decide what became of the stroke the last run was interrupted in, from what the robot
    reports checked against the journal; then stop and empty the queue. See the module
    docstring: in doubt the stroke is redrawn."""
    k = journal.interrupted
    alarms = client.alarms()
    if k is not None and k not in done and not alarms and not journal.known_unfinished(k):
        stroke = next((s for s in plan.strokes if s.index == k), None)
        logged = journal.indices(k)
        if stroke is not None and logged and journal.fully_sent(k):
            last = logged[-1]
            reached = _settle(client, last, timeout_s or 10.0 + 4.0 * _stroke_s(plan, stroke))
            pose = client.get_pose()
            at_lift = _dist((pose.x_mm, pose.y_mm, pose.z_mm), stroke.lift_mm) < 0.5
            if reached == last and at_lift and not client.alarms():
                journal.note_completed(k)
                done.add(k)
    client.force_stop()  # whatever is left in the queue belongs to a stroke drawn again
    client.clear_queue()
    client.clear_alarms()


def _settle(client: DobotClient, last: int, timeout_s: float) -> int:
    """Let a robot that is still working through the queue go on until it reaches ``last``,
    stops moving (index and pose unchanged for :data:`STALL_S`) or raises an alarm; returns
    the index it reached."""
    deadline = time.monotonic() + timeout_s
    seen, still_since = None, time.monotonic()
    while True:
        reached = client.current_index()
        if reached >= last or client.alarms() or time.monotonic() >= deadline:
            return reached
        pose = client.get_pose()
        now = (reached, round(pose.x_mm, 2), round(pose.y_mm, 2), round(pose.z_mm, 2))
        if now != seen:
            seen, still_since = now, time.monotonic()
        elif time.monotonic() - still_since >= STALL_S:
            return reached
        time.sleep(client.poll_s)


def _emergency_lift(client: DobotClient, plan: MotionPlan) -> None:
    """Force-stop, discard the rest of the queue and lift the pen straight up. Best effort:
    when the link itself is gone there is nothing to send, and the original error matters."""
    import contextlib

    with contextlib.suppress(RobotError, OSError):
        client.force_stop()
        client.clear_queue()
        client.clear_alarms()
        pose = client.get_pose()
        up = (pose.x_mm, pose.y_mm, plan.pen_up_mm, pose.r_deg)
        if pose.z_mm < plan.pen_up_mm and point_problem(up, plan.workspace, plan.limits) is None:
            client.start_queue()
            client.wait_for_index(client.ptp(*up), 30.0)
