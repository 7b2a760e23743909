"""The ``calli`` command line: one thin command per stage.

Each command parses options, makes one library call and prints. Heavy libraries (torch, cv2,
tianshou, rerun) are imported inside the commands that need them, so ``calli --help`` is instant.
Conventions for every command: ``-`` is stdin/stdout; JSON goes to stdout when there is no
``-o``; progress and logs go to stderr (``--quiet`` silences them); exit codes are 0 ok,
1 input or processing error, 2 usage; errors are one line unless ``--debug``.
"""

from __future__ import annotations

import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(
    name="calli",
    help="Rewrite calligraphy: glyph image → ordered strokes → tool trajectory → paper.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode="rich",
)


class _State:
    debug = False
    quiet = False


state = _State()


def _console():
    from rich.console import Console

    return Console(stderr=True, quiet=state.quiet, highlight=False)


def log(msg: str) -> None:
    """A line for the user on stderr (never stdout, which pipes carry)."""
    if not state.quiet:
        _console().print(msg)


def fail(msg: str, code: int = 1) -> typer.Exit:
    sys.stderr.write(f"calli: error: {msg}\n")
    return typer.Exit(code)


@contextmanager
def handled():
    """Turn library errors into one line on stderr and an exit code, unless --debug."""
    from calli.errors import CalliError

    try:
        yield
    except typer.Exit:
        raise
    except CalliError as e:
        if state.debug:
            raise
        raise fail(str(e), e.exit_code) from None
    except KeyboardInterrupt:
        raise fail("interrupted", 130) from None
    except (OSError, ValueError) as e:
        if state.debug:
            raise
        raise fail(str(e) or type(e).__name__) from None
    except Exception as e:
        if state.debug:
            raise
        raise fail(
            f"internal error: {type(e).__name__}: {e} (run with --debug for the traceback)"
        ) from None


def _version(value: bool) -> None:
    if value:
        from calli import __version__

        typer.echo(f"calli {__version__}")
        raise typer.Exit()


@app.callback()
def _main(
    debug: Annotated[
        bool, typer.Option("--debug", help="Show tracebacks instead of one-line errors.")
    ] = False,
    quiet: Annotated[
        bool, typer.Option("--quiet", "-q", help="No progress or logs on stderr.")
    ] = False,
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version.")
    ] = False,
) -> None:
    state.debug = debug
    state.quiet = quiet


# --------------------------------------------------------------------------- helpers


_UNITS_MM = {"mm": 1.0, "cm": 10.0, "in": 25.4, "px": 25.4 / 96.0, "pt": 25.4 / 72.0}


def parse_length_mm(text: str) -> float:
    """'80mm', '8cm', '3in', '300px' (CSS px) or a bare number of mm."""
    t = text.strip().lower()
    for unit, k in _UNITS_MM.items():
        if t.endswith(unit):
            t, scale = t[: -len(unit)], k
            break
    else:
        scale = 1.0
    try:
        value = float(t) * scale
    except ValueError:
        raise typer.BadParameter(f"{text!r} is not a length such as 80mm, 8cm or 3in") from None
    if not 0 < value <= 10_000:
        raise typer.BadParameter(f"{text!r} must be between 0 and 10 m")
    return value


def _output_kind(out: str, fmt: str | None, default: str) -> str:
    if fmt:
        return fmt
    suffix = Path(out).suffix.lower().lstrip(".")
    return suffix if out != "-" and suffix else default


In = Annotated[str, typer.Argument(help="Input file, or - for stdin.", show_default=False)]
Out = Annotated[str, typer.Option("--output", "-o", help="Output file, or - for stdout.")]
Rerun = Annotated[
    Path | None,
    typer.Option("--rerun", help="Also log intermediate canvases to this Rerun .rrd file."),
]


# --------------------------------------------------------------------------- commands


@app.command()
def decompose(
    inputs: Annotated[
        list[str] | None,
        typer.Argument(help="Image files or folders (recursive), or - for image bytes on stdin."),
    ] = None,
    output: Annotated[
        str,
        typer.Option("--output", "-o", help="Output file, - for stdout, or a folder for a batch."),
    ] = "-",
    method: Annotated[
        str, typer.Option("--method", "-m", help="model (learned) or skeleton (classical).")
    ] = "default",
    weights: Annotated[
        str | None,
        typer.Option("--weights", help="Model weights (.safetensors); default: shipped."),
    ] = None,
    font: Annotated[
        Path | None,
        typer.Option("--font", help="Render glyphs from a font file or a folder of fonts."),
    ] = None,
    text: Annotated[str | None, typer.Option("--text", help="With --font: the characters.")] = None,
    charset: Annotated[
        str | None, typer.Option("--charset", help="With --font: gb2312, or all the font covers.")
    ] = None,
    size: Annotated[
        int, typer.Option("--size", min=32, max=2048, help="Font glyph size, px.")
    ] = 256,
    workers: Annotated[
        int, typer.Option("--workers", "-j", min=1, help="Processes for a batch.")
    ] = 1,
    resume: Annotated[
        bool, typer.Option("--resume/--no-resume", help="Batch: skip outputs already finished.")
    ] = True,
    rerun: Rerun = None,
) -> None:
    """Recover ordered strokes from glyph images: writes calli.strokes v1.

    [dim]calli decompose glyph.png > strokes.json[/dim]
    [dim]calli decompose scans/ -o strokes/ --workers 2[/dim]
    [dim]calli decompose --font gkai00mp.ttf --text 永字八法 -o yong/[/dim]
    """
    with handled():
        from calli import batch, fonts, formats
        from calli.errors import InputError
        from calli.pipeline import DEFAULT_METHOD, decomposer

        method = DEFAULT_METHOD if method == "default" else method
        if font is None and (text or charset):
            raise InputError("--text and --charset go with --font")
        if font is not None and inputs:
            raise InputError("give images or --font, not both")
        if font is not None and bool(text) == bool(charset):
            raise InputError("with --font, give either --text or --charset")
        inputs = inputs or (["-"] if font is None else [])
        out = Path(output)
        single_font = font is not None and font.is_file() and text and len(text) == 1
        single_image = (
            font is None and len(inputs) == 1 and (inputs[0] == "-" or Path(inputs[0]).is_file())
        )
        if (single_font or single_image) and not (output != "-" and out.is_dir()):
            run = decomposer(method, weights)
            if single_font:
                job = batch.Job(f"{font.name}:{text}", out, font=font, char=text)
                grey, source = batch.load_job_image(job, size), job.name
            else:
                from calli.io import read_image

                grey, source = read_image(inputs[0]), inputs[0]
            strokes = run(grey, source=source)
            if rerun:
                _record_decompose(strokes, grey, rerun)
            write_atomic_json(output, formats.dumps(strokes), inputs)
            if output != "-":
                log(f"wrote {output} ({len(strokes.strokes)} strokes)")
            return
        if output == "-":
            raise InputError("a batch needs an output folder: -o DIR")
        if "-" in inputs:
            raise InputError("stdin (-) takes a single image, not a batch")
        if font is not None:
            files = fonts.font_files(font)
            chars_for = (
                (lambda f: list(dict.fromkeys(text)))
                if text
                else (lambda f: fonts.charset(charset, f))
            )
            jobs = batch.font_jobs(files, chars_for, out)
        else:
            jobs = batch.image_jobs([Path(i) for i in inputs], out)
        if not jobs:
            raise InputError("nothing to decompose: no image files found")
        out.mkdir(parents=True, exist_ok=True)
        report = _run_with_progress(jobs, method, weights, workers, resume)
        log(
            f"{len(report.done)} decomposed, {len(report.skipped)} already done, "
            f"{len(report.failed)} failed → {out}"
        )
        if report.failed:
            for name, why in report.failed:
                sys.stderr.write(f"  failed: {name}: {why}\n")
            raise fail(f"{len(report.failed)} of {len(jobs)} glyphs failed (listed above)")


def write_atomic_json(output: str, text: str, inputs) -> None:
    from calli.io import write_atomic

    write_atomic(output, text, inputs=tuple(inputs))


def _run_with_progress(jobs, method, weights, workers, resume):
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeRemainingColumn,
    )

    from calli.batch import run_batch

    with Progress(
        TextColumn("decompose"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.description}"),
        console=_console(),
        transient=True,
        disable=state.quiet,
    ) as bar:
        task = bar.add_task("", total=len(jobs))
        return run_batch(
            jobs,
            method,
            weights,
            workers=workers,
            resume=resume,
            progress=lambda name: bar.update(task, advance=1, description=name[-40:]),
        )


def _record_decompose(strokes, grey, path: Path) -> None:
    """The input glyph, then the canvas after each stroke on the ``stroke`` timeline."""
    from dataclasses import replace

    import numpy as np

    from calli import render as r
    from calli.record import Recorder

    with Recorder(path, "decompose") as rec:
        rec.image("input", (np.asarray(grey) * 255).astype(np.uint8))
        for i in range(len(strokes.strokes)):
            rec.set_step("stroke", i + 1)
            rec.image(
                "canvas", r.picture(replace(strokes, strokes=strokes.strokes[: i + 1]), order=True)
            )


TOOL_NAMES = ("brush", "fude", "marker")


def _check_tool(tool: str) -> str:
    if tool not in TOOL_NAMES:
        raise typer.BadParameter(f"{tool!r} is not a tool; choose brush, fude or marker")
    return tool


Tool = Annotated[
    str, typer.Option("--tool", "-t", callback=_check_tool, help="brush, fude or marker.")
]


@app.command()
def refine(
    source: In = "-",
    tool: Tool = "brush",
    output: Out = "-",
    weights: Annotated[
        str | None, typer.Option("--weights", help="Policy weights; default: the shipped one.")
    ] = None,
    finetune: Annotated[
        int, typer.Option("--finetune", min=0, help="Continue SAC on this glyph for N steps.")
    ] = 0,
    seed: Annotated[int, typer.Option("--seed", help="Seed for --finetune.")] = 0,
    rerun: Rerun = None,
) -> None:
    """Adapt coarse strokes to a writing tool: writes calli.trajectory v1.

    [dim]calli decompose g.png | calli refine - --tool brush | calli render - -o out.png[/dim]
    """
    with handled():
        from calli import formats
        from calli.io import write_atomic
        from calli.record import Recorder
        from calli.refine.infer import load_policy
        from calli.refine.infer import refine as run

        strokes = formats.load_as(source, formats.Strokes)
        policy = load_policy(tool, weights)
        with Recorder(rerun, "refine") as rec, _progress_bar("finetune", finetune) as step:
            traj = run(
                strokes,
                tool,
                policy=policy,
                finetune_steps=finetune,
                progress=step,
                recorder=rec if rec.enabled else None,
                seed=seed,
            )
        write_atomic(output, formats.dumps(traj), inputs=(source,))
        if output != "-":
            log(f"wrote {output} ({tool}, {len(traj.strokes)} strokes)")


@app.command()
def render(
    source: In = "-",
    output: Out = "-",
    fmt: Annotated[
        str | None,
        typer.Option("--format", "-f", help="png, svg or gcode (default: from the output name)."),
    ] = None,
    size: Annotated[
        int | None, typer.Option("--size", min=8, max=8192, help="PNG width in px.")
    ] = None,
    order: Annotated[
        bool, typer.Option("--order", help="Colour strokes by writing order, blue → red, numbered.")
    ] = False,
    overlay: Annotated[
        bool, typer.Option("--overlay", help="Draw over the source glyph in grey.")
    ] = False,
    width: Annotated[
        str | None,
        typer.Option("--width", help="SVG/G-code width, e.g. 80mm (default: 1 px = 1 CSS px)."),
    ] = None,
    rerun: Rerun = None,
    gcode: Annotated[
        bool, typer.Option("--gcode", help="Write G-code for a GRBL plotter.")
    ] = False,
    pen: Annotated[
        str, typer.Option("--pen", help="G-code: pen on the 'z' axis or 'servo'.")
    ] = "z",
    z_up: Annotated[float, typer.Option("--z-up", help="G-code: pen-up Z, mm.")] = 5.0,
    z_down: Annotated[float, typer.Option("--z-down", help="G-code: pen-down Z, mm.")] = 0.0,
    feed: Annotated[float, typer.Option("--feed", min=1, help="G-code: feed, mm/min.")] = 1500.0,
) -> None:
    """Draw a strokes or trajectory file as PNG, SVG or plotter G-code.

    [dim]calli render strokes.json -o out.png --order[/dim]
    [dim]calli render strokes.json -o out.svg --width 80mm[/dim]
    [dim]calli render art.svg --gcode --pen servo --width 80mm -o art.gcode[/dim]
    """
    with handled():
        from calli import formats
        from calli import render as r
        from calli.io import write_atomic

        kind = "gcode" if gcode else _output_kind(output, fmt, "png")
        kind = "gcode" if kind in ("nc", "gc", "ngc") else kind
        if kind not in ("png", "svg", "gcode"):
            raise fail(f"{output}: cannot write .{kind}; choose png, svg or gcode (use --format)")
        width_mm = parse_length_mm(width) if width else None
        if kind == "gcode":
            from calli.gcode import GcodeSettings, to_gcode
            from calli.plan import load_drawing

            drawing = load_drawing(source, size_mm=width_mm)
            settings = GcodeSettings(pen=pen, z_up_mm=z_up, z_down_mm=z_down, draw_mm_min=feed)
            write_atomic(output, to_gcode(drawing, settings), inputs=(source,))
            if output != "-":
                log(
                    f"wrote {output} ({len(drawing.strokes)} strokes, {drawing.length_mm():.0f} mm)"
                )
            return
        if kind == "png" and output == "-" and sys.stdout.isatty():
            raise fail("refusing to write a PNG to the terminal; give -o FILE.png")
        obj = formats.load_as(source, formats.Strokes, formats.Trajectory)
        data = (
            r.svg(obj, width_mm, order=order) if kind == "svg" else r.png(obj, size, order, overlay)
        )
        if rerun:
            _record_render(obj, rerun, size)
        write_atomic(output, data, inputs=(source,))
        if output != "-":
            log(f"wrote {output} ({len(obj.strokes)} strokes)")


def _record_render(obj, path: Path, size: int | None) -> None:
    """Log the canvas after each stroke on the ``stroke`` timeline."""
    from dataclasses import replace

    from calli import render as r
    from calli.record import Recorder

    with Recorder(path, "render") as rec:
        for i in range(len(obj.strokes)):
            rec.set_step("stroke", i + 1)
            rec.image(
                "canvas", r.picture(replace(obj, strokes=obj.strokes[: i + 1]), size, order=True)
            )


@app.command()
def validate(source: In = "-") -> None:
    """Check any calli file against its schema; print its format and version, or the first error."""
    with handled():
        from calli import formats

        obj = formats.load(source)
        typer.echo(f"{obj.format} v{formats.CURRENT[obj.format]}: valid, {_describe(obj)}")


def _describe(obj) -> str:
    from calli import formats

    if isinstance(obj, formats.Calibration):
        return f"{obj.robot_model}, page {obj.page_width_mm:g}×{obj.page_height_mm:g} mm"
    n = len(obj.strokes)
    canvas = f"{obj.canvas.width_px}×{obj.canvas.height_px} px"
    if isinstance(obj, formats.Trajectory):
        return f"{obj.tool.name}, {n} strokes, {sum(len(p) for p in obj.strokes)} poses, {canvas}"
    return f"{n} strokes, {sum(len(s.segments) for s in obj.strokes)} segments, {canvas}"


@app.command()
def example(
    name: Annotated[str, typer.Argument(help="Which bundled glyph (see --list).")] = "yong",
    output: Out = "-",
    list_: Annotated[bool, typer.Option("--list", help="List the bundled glyphs.")] = False,
) -> None:
    """Write a bundled glyph image (a PNG), for trying calli without data of your own.

    [dim]calli example | calli decompose - | calli render - -o yong.png[/dim]
    """
    with handled():
        from calli.errors import InputError
        from calli.io import write_atomic
        from calli.resources import data_dir

        found = {p.stem: p for p in sorted((data_dir() / "examples").glob("*.png"))}
        if list_:
            typer.echo("\n".join(found))
            return
        if name not in found:
            raise InputError(f"no bundled glyph {name!r}; choose one of {', '.join(found)}")
        if output == "-" and sys.stdout.isatty():
            raise fail("refusing to write a PNG to the terminal; pipe it or give -o FILE.png")
        write_atomic(output, found[name].read_bytes())


@contextmanager
def _progress_bar(label: str, total: int):
    """A rich bar on stderr; yields ``step(done, total, scores)``. Silent when total is 0."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    with Progress(
        TextColumn(label),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.description}"),
        console=_console(),
        transient=True,
        disable=state.quiet or total <= 0,
    ) as bar:
        task = bar.add_task("", total=max(total, 1))

        def step(done: int, total_: int, scores: dict | None = None) -> None:
            desc = " ".join(f"{k} {v:.3g}" for k, v in (scores or {}).items() if _is_num(v))
            bar.update(task, completed=done, total=total_, description=desc[:60])

        yield step


def _is_num(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def parse_xy(text: str | None, what: str = "--at") -> tuple[float, float] | None:
    """'X,Y' in mm."""
    if text is None:
        return None
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise typer.BadParameter(f"{what} takes X,Y in mm, e.g. 10,20; got {text!r}") from None
    return (x, y)


Port = Annotated[
    str | None, typer.Option("--port", "-p", help="Serial port of the arm, e.g. /dev/ttyUSB0.")
]
Calib = Annotated[
    Path | None, typer.Option("--calibration", "-c", help="A calli.calibration file.")
]
Baud = Annotated[int, typer.Option("--baud", help="Serial speed.")]


def _load_calibration(path: Path | None, required: bool = True):
    from calli import formats
    from calli.errors import InputError

    if path is None:
        if required:
            raise InputError("give --calibration CAL.json (make one with `calli calibrate`)")
        return None
    return formats.load_as(path, formats.Calibration)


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
    journal: Annotated[
        Path | None, typer.Option("--journal", help="Journal file (default: FILE.journal.json).")
    ] = None,
    home: Annotated[bool, typer.Option("--home", help="Home the arm first.")] = False,
    gcode: Annotated[
        Path | None,
        typer.Option("--gcode", help="Write GRBL G-code here instead of moving an arm."),
    ] = None,
    baud: Baud = 115200,
) -> None:
    """Write a trajectory, strokes file or SVG with a Dobot Magician (or as G-code).

    Every point, including approach and travel, is checked against the reach, z range and
    joint limits before the first motion. Ctrl-C force-stops the arm and lifts the pen.

    [dim]calli write yong-brush.json --port /dev/ttyUSB0 --calibration cal.json --size 60mm[/dim]
    """
    with handled():
        from calli.io import write_atomic
        from calli.plan import load_drawing

        cal = _load_calibration(calibration, required=gcode is None)
        size_mm = parse_length_mm(size) if size else None
        drawing = load_drawing(source, size_mm=size_mm, at_mm=parse_xy(at) or (0.0, 0.0))
        if gcode is not None:
            from calli.gcode import GcodeSettings, to_gcode

            settings = GcodeSettings(width_to_z=cal.width_to_z if cal else None)
            if cal is not None:
                settings = GcodeSettings(
                    z_up_mm=cal.pen_up_mm, z_down_mm=cal.touch_mm, width_to_z=cal.width_to_z
                )
            write_atomic(gcode, to_gcode(drawing, settings), inputs=(source,))
            log(f"wrote {gcode} ({len(drawing.strokes)} strokes)")
            return
        from calli.robot.write import Journal, execute, file_sha256, plan_motion, preview_png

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
        j = Journal.open(jpath, plan, resume=resume, source_sha256=sha)
        with DobotClient(open_port(port, baud)) as client, _stroke_bars() as progress:
            report = execute(plan, client, journal=j, resume=resume, home=home, progress=progress)
        log(
            f"drew {len(report.drawn)} strokes ({len(report.skipped)} already done) in "
            f"{report.elapsed_s:.1f} s, {report.commands} commands"
        )


@contextmanager
def _stroke_bars():
    """One progress bar per stroke, on stderr."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        console=_console(),
        disable=state.quiet,
    ) as bars:
        tasks: dict[int, int] = {}

        def progress(p) -> None:
            if p.phase == "skip":
                return
            if p.stroke not in tasks:
                label = f"stroke {p.stroke + 1}/{p.strokes}"
                tasks[p.stroke] = bars.add_task(label, total=max(p.commands, 1))
            bars.update(tasks[p.stroke], completed=p.commands if p.phase == "done" else p.sent)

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
    baud: Baud = 115200,
) -> None:
    """Run a Dobot Magician emulator on a pseudo-terminal; prints its port, runs until Ctrl-C.

    [dim]calli emulate --preview drawn.png   # then: calli write FILE --port <printed port>[/dim]
    """
    with handled():
        import time

        from calli.io import write_atomic
        from calli.robot.emulator import DobotEmulator

        cal = _load_calibration(calibration, required=False)
        paper = cal.touch_mm if cal else 0.0
        emu = DobotEmulator(paper_z_mm=paper + 0.05, time_scale=speed, baud=baud)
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
            kw = {}
            if cal is not None:
                from calli.robot.write import width_from_z

                kw["width_mm"] = lambda z: width_from_z(cal.width_to_z, z)
            from calli.robot.emulator import png_bytes

            write_atomic(preview, png_bytes(emu.render_png(None, **kw)))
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
    with handled():
        from calli import calibrate as C
        from calli.io import write_atomic

        cal = _load_calibration(calibration, required=False)
        touch = cal.touch_mm if cal else 0.0
        levels = C.ladder_levels(touch, depth, steps)
        plan = C.ladder_plan(cal, levels, line, spacing, at_mm=parse_xy(at) or (5.0, 5.0))
        typer.echo(plan.summary().text())
        if not dry_run:
            if port is None:
                raise fail("give --port PORT (or --dry-run)")
            from calli.robot.client import DobotClient, open_port
            from calli.robot.write import execute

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
        float, typer.Option("--angle", help="Direction of the page's +x in robot degrees.")
    ] = -90.0,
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
    with handled():
        from dataclasses import replace

        from calli import calibrate as C
        from calli.errors import InputError

        w_mm, h_mm = parse_length_mm(width), parse_length_mm(height)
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
            affine = C.page_from_entry(parse_xy(origin, "--origin"), angle)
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


train_app = typer.Typer(help="Train the shipped models (long jobs: checkpoints and resume).")
app.add_typer(train_app, name="train")


@train_app.command("decompose")
def train_decompose(
    phase: Annotated[
        int, typer.Option("--phase", min=1, max=2, help="1: line drawings, 2: glyphs.")
    ],
    out: Annotated[Path, typer.Option("--out", help="Run folder (checkpoints, logs).")] = Path(
        "runs/decompose"
    ),
    config: Annotated[
        Path | None, typer.Option("--config", help="TrainConfig JSON (default: the recipe).")
    ] = None,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    init_from: Annotated[
        Path | None, typer.Option("--init-from", help="Start from these weights (phase 2).")
    ] = None,
    resume: Annotated[bool, typer.Option("--resume/--no-resume")] = True,
    minutes: Annotated[
        float | None, typer.Option("--minutes", min=0.05, help="Stop after this wall time.")
    ] = None,
    iterations: Annotated[
        int | None, typer.Option("--iterations", min=1, help="Override the config's iterations.")
    ] = None,
    rerun: Rerun = None,
) -> None:
    """Train the CNN-LSTM decomposer (unsupervised: images only), phase 1 then phase 2."""
    with handled():
        from dataclasses import replace

        from calli.decompose.train import TrainConfig, train
        from calli.record import Recorder

        cfg = TrainConfig.from_json(_read_text(config)) if config else TrainConfig()
        if iterations:
            cfg = replace(cfg, iterations=iterations)
        with (
            Recorder(rerun, "train_decompose") as rec,
            _progress_bar(f"phase {phase}", cfg.iterations) as step,
        ):
            path = train(
                phase,
                cfg,
                seed=seed,
                out_dir=out,
                resume=resume,
                init_from=init_from,
                progress=step,
                recorder=rec if rec.enabled else None,
                max_minutes=minutes,
            )
        log(f"weights: {path}")


@train_app.command("refine")
def train_refine(
    tool: Tool = "brush",
    out: Annotated[Path, typer.Option("--out", help="Run folder (checkpoints, logs).")] = Path(
        "runs/refine"
    ),
    config: Annotated[
        Path | None, typer.Option("--config", help="SACSettings JSON (default: the recipe).")
    ] = None,
    manifest: Annotated[str, typer.Option("--manifest", help="Training manifest.")] = "train_1000",
    glyphs: Annotated[int | None, typer.Option("--glyphs", min=1, help="Use the first N.")] = None,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    minutes: Annotated[float | None, typer.Option("--minutes", min=0.05)] = None,
    steps: Annotated[int | None, typer.Option("--steps", min=1, help="Total env steps.")] = None,
) -> None:
    """Train one tool's SAC policy across many glyphs of a training manifest."""
    with handled():
        import json
        from dataclasses import replace

        from calli.refine.sac import SACSettings, train_policy, training_glyphs

        settings = SACSettings(**json.loads(_read_text(config))) if config else SACSettings()
        if steps:
            settings = replace(settings, total_steps=steps)
        log(f"decomposing the {manifest} glyphs (cached in {out / 'coarse'}) …")
        data = training_glyphs(manifest, glyphs, cache=out / "coarse")
        with _progress_bar(f"train {tool}", settings.total_steps) as step:
            path = train_policy(
                tool, data, settings, seed, out / tool, progress=step, max_minutes=minutes
            )
        log(f"policy: {path}")


def _read_text(path: Path) -> str:
    from calli.errors import InputError

    if not path.is_file():
        raise InputError(f"{path}: no such file")
    return path.read_text(encoding="utf-8")


bench_app = typer.Typer(
    help="Measure decompose methods against ground truth (SNR, Chamfer, IoU, order).",
    invoke_without_command=True,
    no_args_is_help=False,
)
app.add_typer(bench_app, name="bench")


@bench_app.callback()
def bench(
    ctx: typer.Context,
    method: Annotated[
        list[str] | None,
        typer.Option(
            "--method",
            "-m",
            help="gt, sorted-gt, skeleton, model, or model:WEIGHTS (repeatable).",
        ),
    ] = None,
    set_name: Annotated[str, typer.Option("--set", help="Benchmark set.")] = "kaiti200",
    limit: Annotated[
        int | None, typer.Option("--limit", min=1, help="Only the first N glyphs.")
    ] = None,
    output: Annotated[
        Path | None, typer.Option("--output", "-o", help="Write the report JSON.")
    ] = None,
    sheet: Annotated[
        Path | None, typer.Option("--sheet", help="Write a contact sheet PNG.")
    ] = None,
) -> None:
    """Run decompose methods over a benchmark set and print the table.

    [dim]calli bench --method gt --method skeleton --method model -o report.json[/dim]
    """
    if ctx.invoked_subcommand is not None:
        return
    with handled():
        import json

        from calli.bench import run as bench_run
        from calli.io import write_atomic

        methods = method or ["gt", "sorted-gt", "skeleton", "model"]
        for m in methods:
            if m == "model" or m.startswith("model:"):
                bench_run.register(m, _bench_model(m.partition(":")[2] or None))
        for p in (output, sheet):
            if p is not None and not p.parent.is_dir():
                raise fail(f"{p}: the folder {p.parent} does not exist")
        report = _bench_with_progress(bench_run, methods, set_name, limit)
        headers, rows = bench_run.table_rows(report)
        from rich.console import Console
        from rich.table import Table

        table = Table(title=f"{set_name}: {report.n_glyphs} glyphs", title_justify="left")
        for i, h in enumerate(headers):
            table.add_column(h, justify="left" if i == 0 else "right")
        for r in rows:
            table.add_row(*r)
        Console(highlight=False, width=None if sys.stdout.isatty() else 132).print(table)
        if output:
            write_atomic(output, json.dumps(bench_run.report_json(report), indent=1) + "\n")
            log(f"wrote {output}")
        if sheet:
            bench_run.contact_sheet(report, sheet)
            log(f"wrote {sheet}")


def _bench_model(weights: str | None):
    from calli.pipeline import decomposer

    run = decomposer("model", weights)
    return lambda image, glyph: run(image, source=glyph.char)


def _bench_with_progress(bench_run, methods, set_name, limit):
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    with Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        console=_console(),
        transient=True,
        disable=state.quiet,
    ) as bar:
        tasks: dict[str, int] = {}

        def progress(name: str, i: int, n: int) -> None:
            if name not in tasks:
                tasks[name] = bar.add_task(name, total=n)
            bar.update(tasks[name], completed=i)

        return bench_run.run_bench(methods, set_name, limit, progress)


@bench_app.command("build")
def bench_build(
    out: Annotated[
        Path | None, typer.Option("--out", help="Where to build (default: the package data).")
    ] = None,
    check: Annotated[
        bool, typer.Option("--check", help="Rebuild in a temporary folder and compare checksums.")
    ] = False,
) -> None:
    """Rebuild the benchmark set and training manifests from Debian's font and hanzi-writer-data."""
    with handled():
        from calli.bench import build as b

        args = (["--out", str(out)] if out else []) + (["--check"] if check else [])
        code = b.main(args)
        if code:
            raise typer.Exit(code)


def main() -> None:
    app(prog_name="calli")


if __name__ == "__main__":
    main()
