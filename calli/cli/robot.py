"""Commands that drive hardware: write, emulate, calibrate."""

from __future__ import annotations

import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

from calli.cli._base import (
    Baud,
    Calib,
    In,
    Port,
    _load_calibration,
    _progress,
    app,
    fail,
    handled,
    log,
    parse_length_mm,
    parse_xy,
)
from calli.errors import RobotError


@app.command()
def write(
    source: In = "-",
    port: Port = None,
    calibration: Calib = None,
    size: Annotated[
        str | None, typer.Option("--size", help="Width of the canvas on paper, e.g. 80mm.")
    ] = None,
    at: Annotated[
        str | None, typer.Option("--at", help="X,Y (page mm) of the drawing's top-left corner.")
    ] = None,
    dry_run: Annotated[
        bool, typer.Option("--dry-run", help="Print the plan and a time estimate; move nothing.")
    ] = False,
    preview: Annotated[
        Path | None, typer.Option("--preview", help="Render what the arm will draw to a PNG.")
    ] = None,
    resume: Annotated[
        bool, typer.Option("--resume", help="Continue an interrupted run from its journal.")
    ] = False,
    restart: Annotated[
        bool,
        typer.Option("--restart", help="Start again from stroke 1 although a run was cut short."),
    ] = False,
    journal: Annotated[
        Path | None, typer.Option("--journal", help="Journal file (default: FILE.journal.json).")
    ] = None,
    home: Annotated[bool, typer.Option("--home", help="Home the arm first.")] = False,
    gcode: Annotated[
        Path | None,
        typer.Option("--gcode", help="Write GRBL G-code here instead of moving an arm."),
    ] = None,
    plotter: Annotated[
        str, typer.Option("--plotter", help="G-code: plotter profile, grbl-z or grbl-servo.")
    ] = "grbl-z",
    baud: Baud = 115200,
) -> None:
    """Write a trajectory, strokes file (a glyph or a page) or SVG with a Dobot Magician (or as
    G-code).

    The drawing must stay on the calibrated page, and every point, including approach and
    travel, is checked against the reach, z range and joint limits before the first motion.
    Ctrl-C force-stops the arm and lifts the pen; --resume continues from the journal.

    [dim]calli write yong-brush.json --port /dev/ttyUSB0 --calibration cal.json --size 60mm[/dim]
    [dim]calli write page-fude.json -p /dev/ttyUSB0 -c cal.json   # a page from calli compose[/dim]
    """
    # Usage errors (exit 2) before any work: click reports a BadParameter raised here.
    size_mm = parse_length_mm(size) if size else None
    at_mm = parse_xy(at) or (0.0, 0.0)
    with handled():
        from calli.io import write_atomic
        from calli.plan import load_drawing

        if resume and restart:
            raise fail("give --resume or --restart, not both", 2)
        cal = _load_calibration(calibration, required=gcode is None)
        drawing = load_drawing(source, size_mm=size_mm, at_mm=at_mm)
        for note in drawing.notes:
            log(f"{source}: {note}")
        if gcode is not None:
            from calli.gcode import plotter as profile
            from calli.gcode import to_gcode

            settings = profile(plotter)  # pen heights are the plotter's, not the arm's z
            if cal is not None:
                from calli.robot.motion import check_on_page

                check_on_page(drawing, cal)
            write_atomic(gcode, to_gcode(drawing, settings), inputs=(source,))
            log(f"wrote {gcode} ({len(drawing.strokes)} strokes, {plotter})")
            return
        from calli.robot.execute import execute
        from calli.robot.journal import Journal, file_sha256
        from calli.robot.motion import plan_motion, preview_png

        plan = plan_motion(drawing, cal)  # raises before any motion if a point is unsafe
        if preview:
            write_atomic(preview, preview_png(plan), inputs=(source,))
            log(f"wrote {preview}")
        if dry_run:
            typer.echo(plan.summary().text())
            for line in plan.lines():
                typer.echo(line)
            return
        if port is None:
            raise fail("give --port PORT (or --dry-run to only plan)")
        from calli.robot.client import DobotClient, open_port

        jpath = journal or Path(f"{source if source != '-' else 'calli-write'}.journal.json")
        sha = file_sha256(source) if source != "-" else None
        if not resume and not restart:
            resume = _ask_about_earlier_run(jpath)
        serial_port = open_port(port, baud)  # a missing port fails before any file is written
        j = Journal.open(jpath, plan, resume=resume, source_sha256=sha)
        n = len(plan.strokes)
        try:
            with DobotClient(serial_port) as client, _stroke_bars(plan) as progress:
                report = execute(
                    plan, client, journal=j, resume=resume, home=home, progress=progress
                )
        except RobotError as e:
            done = len(j.completed)
            hint = f"{done} of {n} strokes are done; continue with --resume (journal {jpath})"
            raise type(e)(f"{e}; {hint}") from None
        except KeyboardInterrupt:
            done = len(j.completed)
            raise fail(
                f"interrupted after {done} of {n} strokes, the pen lifted; continue with "
                f"--resume (journal {jpath})",
                130,
            ) from None
        log(
            f"drew {len(report.drawn)} strokes ({len(report.skipped)} already done) in "
            f"{report.elapsed_s:.1f} s, {report.commands} commands"
        )


def _ask_about_earlier_run(jpath: Path) -> bool:
    """When a journal says an earlier run stopped short: ask (on a terminal) whether to resume
    it, or refuse naming --resume and --restart. Returns whether to resume."""
    from calli.errors import InputError
    from calli.robot.journal import Journal

    if not jpath.exists():
        return False
    try:
        earlier = Journal.load(jpath)
    except InputError:
        return False  # not ours to judge: it is replaced
    if not earlier.pending:
        return False
    done, total = len(earlier.completed), earlier.doc.get("strokes", "?")
    what = f"an earlier run stopped after {done} of {total} strokes (journal {jpath})"
    if sys.stdin.isatty() and sys.stderr.isatty():
        answer = typer.prompt(f"{what}: [r]esume, [s]tart again or [q]uit?", default="r")
        if answer.strip().lower().startswith("r"):
            return True
        if answer.strip().lower().startswith("s"):
            return False
        raise typer.Exit(1)
    raise InputError(f"{what}: give --resume to continue it or --restart to start again")


@contextmanager
def _stroke_bars(plan=None):
    """One progress bar per stroke, on stderr; on a page, one per glyph (its strokes' commands
    together)."""
    from rich.progress import TextColumn

    chars = plan.glyph_chars if plan is not None else ()
    per_glyph: dict[int | None, int] = {}
    if chars:
        for s in plan.strokes:
            per_glyph[s.glyph] = per_glyph.get(s.glyph, 0) + s.commands
    with _progress(TextColumn("{task.description}"), transient=False) as bars:
        tasks: dict = {}
        done: dict = {}

        def progress(p) -> None:
            if p.phase == "skip":
                return
            if chars and p.glyph is not None:
                key, total = ("g", p.glyph), per_glyph[p.glyph]
                label = f"glyph {p.glyph + 1}/{len(chars)} {chars[p.glyph] or ''}"
            else:
                key, total, label = p.stroke, p.commands, f"stroke {p.stroke + 1}/{p.strokes}"
            if key not in tasks:
                tasks[key] = bars.add_task(label, total=max(total, 1))
                done[key] = 0
            sent = p.commands if p.phase == "done" else p.sent
            bars.update(tasks[key], completed=done[key] + sent)
            if p.phase == "done":
                done[key] += p.commands

        yield progress


@app.command()
def emulate(
    preview: Annotated[
        Path | None, typer.Option("--preview", help="On exit, render what the pen drew to a PNG.")
    ] = None,
    calibration: Calib = None,
    seconds: Annotated[
        float | None, typer.Option("--seconds", min=0.1, help="Stop after this long.")
    ] = None,
    speed: Annotated[
        float | None, typer.Option("--speed", min=0.01, help="Simulate motion at N× real time.")
    ] = None,
    clear_resets_index: Annotated[
        bool,
        typer.Option(
            "--clear-resets-index", help="A queue clear restarts the indices from 1 (else kept)."
        ),
    ] = False,
    baud: Baud = 115200,
) -> None:
    """Run a Dobot Magician emulator on a pseudo-terminal; prints its port, runs until Ctrl-C.

    With --calibration the preview shows the page as it reads; without, the robot's top view.

    [dim]calli emulate --preview drawn.png   # then: calli write FILE --port <printed port>[/dim]
    """
    with handled():
        import time

        from calli.io import write_atomic
        from calli.robot.emulator import DobotEmulator

        cal = _load_calibration(calibration, required=False)
        paper = cal.touch_mm if cal else 0.0
        emu = DobotEmulator(
            paper_z_mm=paper + 0.05,
            time_scale=speed,
            baud=baud,
            clear_resets_index=clear_resets_index,
        )
        typer.echo(emu.start())
        sys.stdout.flush()
        log("emulating a Dobot Magician; Ctrl-C to stop")
        t0 = time.monotonic()
        try:
            while seconds is None or time.monotonic() - t0 < seconds:
                time.sleep(0.05)
        except KeyboardInterrupt:
            pass
        finally:
            emu.stop()
        if preview:
            from calli.robot.emulator import png_bytes

            if cal is not None:  # on the page, as it reads (widths from z)
                from calli.robot.motion import draw_on_page, plan_runs

                page = plan_runs([], cal)  # an empty plan: the page and its width→z
                image = draw_on_page(page, [list(t) for t in emu.touches])
            else:  # the robot's top view
                image = emu.render_png(None)
            write_atomic(preview, png_bytes(image))
            log(f"wrote {preview} ({len(emu.touches)} pen-down runs)")


calibrate_app = typer.Typer(
    help="Calibrate a robot: draw a z ladder, fit width → z, place the page.",
    no_args_is_help=True,
)
app.add_typer(calibrate_app, name="calibrate")


@calibrate_app.command("ladder")
def calibrate_ladder(
    port: Port = None,
    calibration: Calib = None,
    steps: Annotated[int, typer.Option("--steps", min=2, max=40, help="Lines (z levels).")] = 7,
    depth: Annotated[
        float, typer.Option("--depth", min=0.1, help="Deepest press below touch, mm.")
    ] = 6.0,
    line: Annotated[float, typer.Option("--line", min=5, help="Line length, mm.")] = 50.0,
    spacing: Annotated[float, typer.Option("--spacing", min=1, help="Line spacing, mm.")] = 4.0,
    at: Annotated[str | None, typer.Option("--at", help="X,Y page mm of the first line.")] = None,
    template: Annotated[
        Path, typer.Option("--template", "-o", help="Write the CSV to fill in with widths.")
    ] = Path("ladder.csv"),
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Plan only.")] = False,
    baud: Baud = 115200,
) -> None:
    """(a) Draw lines at stepped z heights; measure their widths into the CSV it writes."""
    first = parse_xy(at) or (5.0, 5.0)  # usage errors: exit 2, before any work
    with handled():
        from calli import calibrate as C
        from calli.io import write_atomic

        cal = _load_calibration(calibration, required=False)
        touch = cal.touch_mm if cal else 0.0
        levels = C.ladder_levels(touch, depth, steps)
        plan = C.ladder_plan(cal, levels, line, spacing, at_mm=first)
        typer.echo(plan.summary().text())
        if not dry_run:
            if port is None:
                raise fail("give --port PORT (or --dry-run)")
            from calli.robot.client import DobotClient, open_port
            from calli.robot.execute import execute

            with DobotClient(open_port(port, baud)) as client, _stroke_bars() as progress:
                execute(plan, client, progress=progress)
        write_atomic(template, C.measurement_template(levels))
        log(f"wrote {template}: measure each line's width and fill in width_mm")


@calibrate_app.command("fit")
def calibrate_fit(
    measurements: Annotated[
        Path, typer.Option("--measurements", "-m", help="CSV of z_mm,width_mm.")
    ],
    output: Annotated[Path, typer.Option("--output", "-o", help="The calibration to write.")],
    calibration: Calib = None,
    kind: Annotated[
        str, typer.Option("--kind", help="linear or piecewise-linear (the one saved).")
    ] = "piecewise-linear",
    knots: Annotated[int, typer.Option("--knots", min=2, max=8, help="Piecewise knots.")] = 3,
    plot: Annotated[Path | None, typer.Option("--plot", help="Write a plot of the fits.")] = None,
) -> None:
    """(b) Fit width → z (linear and piecewise-linear) from measured widths; report residuals."""
    with handled():
        from calli import calibrate as C
        from calli.errors import InputError
        from calli.io import write_atomic

        if kind not in ("linear", "piecewise-linear"):
            raise InputError(f"--kind must be linear or piecewise-linear, not {kind!r}")
        m = C.read_measurements(measurements)
        fits, res = {}, {}
        for k in ("linear", "piecewise-linear"):
            fits[k], res[k] = C.fit_width_to_z(m, k, knots)
            rms = float((res[k] ** 2).mean() ** 0.5) if len(res[k]) else 0.0
            worst = float(abs(res[k]).max()) if len(res[k]) else 0.0
            typer.echo(f"{k:17s} rms {rms:.3f} mm, max {worst:.3f} mm, knots {fits[k].knots}")
        base = _load_calibration(calibration, required=False) or C.make_calibration()
        cal = C.with_fit(base, fits[kind], m)
        if (cal.touch_mm, cal.pen_up_mm) != (base.touch_mm, base.pen_up_mm):
            log(
                f"touch z {base.touch_mm:g} → {cal.touch_mm:g} mm (the fit's narrowest line), "
                f"pen-up {base.pen_up_mm:g} → {cal.pen_up_mm:g} mm"
            )
        if plot:
            write_atomic(plot, C.plot_fit(m, fits, None))
            log(f"wrote {plot}")
        C.save_calibration(cal, output)
        log(f"wrote {output} ({kind})")


@calibrate_app.command("page")
def calibrate_page(
    output: Annotated[Path, typer.Option("--output", "-o", help="The calibration to write.")],
    width: Annotated[str, typer.Option("--width", help="Page width, e.g. 80mm.")] = "80mm",
    height: Annotated[str, typer.Option("--height", help="Page height, e.g. 80mm.")] = "80mm",
    origin: Annotated[
        str | None, typer.Option("--origin", help="Robot X,Y (mm) of the page's top-left corner.")
    ] = None,
    angle: Annotated[
        float,
        typer.Option(
            "--angle",
            help="Direction of the page's +x in robot degrees: 90 reads upright facing the "
            "robot, -90 from behind it.",
        ),
    ] = 90.0,
    jog: Annotated[
        bool, typer.Option("--jog", help="Read the two top corners from the arm (jog to each).")
    ] = False,
    port: Port = None,
    calibration: Calib = None,
    touch: Annotated[
        float | None, typer.Option("--touch", help="Touch height, robot z mm.")
    ] = None,
    pen_up: Annotated[float | None, typer.Option("--pen-up", help="Travel height, mm.")] = None,
    baud: Baud = 115200,
) -> None:
    """(c) Place the page from entered coordinates or by jogging to two corners; check reach."""
    w_mm, h_mm = parse_length_mm(width), parse_length_mm(height)  # usage errors: exit 2
    entered = parse_xy(origin, "--origin") if origin else None
    with handled():
        from dataclasses import replace

        from calli import calibrate as C
        from calli.errors import InputError

        z_touch = touch
        if jog:
            if port is None:
                raise InputError("--jog needs --port")
            from calli.robot.client import DobotClient, open_port

            with DobotClient(open_port(port, baud)) as client:
                typer.prompt("jog the pen to the page's TOP-LEFT corner, then press Enter", "")
                a = C.jog_corner(client)
                typer.prompt("now to the TOP-RIGHT corner, then press Enter", "")
                b = C.jog_corner(client)
            affine = C.page_from_corners(a[:2], b[:2], w_mm, h_mm)
            z_touch = (a[2] + b[2]) / 2 if z_touch is None else z_touch
        elif origin:
            affine = C.page_from_entry(entered, angle)
        else:
            raise InputError("give --origin X,Y (and --angle) or --jog --port PORT")
        base = _load_calibration(calibration, required=False)
        kw = {"page_to_robot": affine, "page_width_mm": w_mm, "page_height_mm": h_mm}
        if base is None:
            cal = C.make_calibration(
                **kw, touch_mm=z_touch or 0.0, **({"pen_up_mm": pen_up} if pen_up else {})
            )
        else:
            cal = replace(base, **kw)
            if z_touch is not None:
                cal = replace(cal, touch_mm=z_touch)
            if pen_up is not None:
                cal = replace(cal, pen_up_mm=pen_up)
            C.check_page(cal)
        C.save_calibration(cal, output)
        log(f"wrote {output}: page {w_mm:g}×{h_mm:g} mm, reachable")
