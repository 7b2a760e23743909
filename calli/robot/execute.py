"""Sending a checked :class:`~calli.robot.motion.MotionPlan` to the arm, stroke by stroke.

Clears alarms, sets speeds from the calibration, queues PTP/CP commands, waits on queue
indices while polling alarms, records progress in the journal, and on Ctrl-C, an alarm or a
stop request force-stops the arm and lifts the pen.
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

    A fresh run clears the robot's queue; a resume never does (it may still hold the
    interrupted stroke, which is then allowed to finish before the stroke is restarted from its
    start with the pen lifted). ``home`` homes first (needed after power-up: the base encoder
    is incremental). ``should_stop()`` is polled between commands; when it returns true the
    arm is stopped and the pen lifted, and the report says ``stopped``. KeyboardInterrupt does
    the same and is re-raised. Flow control (the queue's free space) is the client's.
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
        client.clear_alarms()
        if resume:
            _settle_interrupted(plan, client, journal, done, wait_timeout_s)
        else:
            client.clear_queue()
        _set_speeds(client, plan)
        client.start_queue()
        _lift_if_down(client, plan)  # before homing too: never drag the pen across the page
        if home:
            client.wait_for_index(client.home(), wait_timeout_s or 60.0)
        todo = [s for s in plan.strokes if s.index not in done]
        for s in plan.strokes:
            if s.index in done and progress:
                progress(Progress(s.index, n, 0, s.commands, "skip"))
        if todo:
            _check_travel(client, plan, todo[0])
        for s in todo:
            current, sent, sent_all = s.index, [], False
            for send in _commands(client, plan, s):
                if should_stop is not None and should_stop():
                    raise _StopRequested
                sent.append(send())
                sent_total += 1
                if progress:
                    progress(Progress(s.index, n, len(sent), s.commands, "send"))
            indices[s.index] = (sent[0], sent[-1])
            sent_all = True
            if journal is not None:
                journal.note_sent(s.index, sent, complete=True)
            if progress:
                progress(Progress(s.index, n, len(sent), s.commands, "wait"))
            limit = wait_timeout_s or 10.0 + 4.0 * _stroke_s(plan, s)
            client.wait_for_index(sent[-1], limit)
            if journal is not None:
                journal.note_completed(s.index)
            drawn.append(s.index)
            done.add(s.index)
            current = None
            if progress:
                progress(Progress(s.index, n, len(sent), s.commands, "done"))
    except _StopRequested:
        _note_partial(journal, current, sent, sent_all)
        _emergency_lift(client, plan)
        return report(stopped=True)
    except KeyboardInterrupt:
        _note_partial(journal, current, sent, sent_all)
        _emergency_lift(client, plan)
        raise
    except PortError:
        _note_partial(journal, current, sent, sent_all)  # the link is gone: send nothing more
        raise
    except RobotError:
        _note_partial(journal, current, sent, sent_all)
        _emergency_lift(client, plan)  # e.g. an alarm paused the queue with the pen down
        raise
    return report(stopped=False)


def _note_partial(
    journal: Journal | None, stroke: int | None, sent: list[int], sent_all: bool
) -> None:
    """Record the indices of a stroke cut short while being sent (one whose every command
    was queued is already recorded as such, and stays so)."""
    if journal is not None and stroke is not None and not sent_all:
        journal.note_sent(stroke, sent, complete=False)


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
    """Decide what became of the stroke a disconnect interrupted, without clearing the queue:
    if the robot executed all its commands it is finished; if it still holds some of them it
    is allowed to finish those (it is the same stroke, drawn along the same path) and the
    stroke is then restarted. A robot whose counter is behind the stroke was restarted."""
    k = journal.interrupted
    logged = journal.indices(k) if k is not None else []
    if k is None or k in done or not logged:
        return
    stroke = next((s for s in plan.strokes if s.index == k), None)
    reached, first, last = client.current_index(), logged[0], logged[-1]
    if stroke is None or reached < first - 1:
        return
    if reached < last:
        client.start_queue()
        client.wait_for_index(last, timeout_s or 10.0 + 4.0 * _stroke_s(plan, stroke))
        reached = client.current_index()
    # Every command of the stroke executed (a lost reply may have hidden the lift's index),
    # and the arm stands where the lift ends.
    pose = client.get_pose()
    at_lift = _dist((pose.x_mm, pose.y_mm, pose.z_mm), stroke.lift_mm) < 0.5
    if journal.fully_sent(k) or (at_lift and reached >= first + stroke.commands - 1):
        journal.note_completed(k)
        done.add(k)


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
