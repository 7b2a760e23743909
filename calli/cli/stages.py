"""Commands for the pipeline's stages: decompose, refine, render, validate, example."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from calli.cli._base import (
    In,
    Out,
    Rerun,
    Tool,
    _output_kind,
    _progress,
    _progress_bar,
    app,
    fail,
    handled,
    log,
    parse_length_mm,
)

# --------------------------------------------------------------------------- commands


def _check_executor(value: str) -> str:
    from calli.batch import EXECUTORS

    if value not in EXECUTORS:
        raise typer.BadParameter(f"{value!r}: choose one of {', '.join(EXECUTORS)}")
    return value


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
        str | None,
        typer.Option(
            "--method",
            "-m",
            help="skeleton (the rules), learned (segmentation learned from stroke data), model"
            " (the paper's unsupervised CNN-LSTM) or reference (known characters), or a whole"
            " spec such as skeleton+fit+rules or model:WEIGHTS  \\[default: reference for a"
            " known character (--char, --font), else learned]",
            show_default=False,
        ),
    ] = None,
    weights: Annotated[
        str | None,
        typer.Option("--weights", help="Model weights (.safetensors)  \\[default: shipped]"),
    ] = None,
    fit: Annotated[
        bool | None,
        typer.Option(
            "--fit/--no-fit",
            help="Fit the strokes' geometry to the image  \\[default: fit]",
            show_default=False,
        ),
    ] = None,
    order: Annotated[
        str | None,
        typer.Option(
            "--order",
            help="rules (the writing rules), learned (the learned pairwise order) or drawn"
            " (the model's own)  \\[default: the method's own: learned for learned, rules"
            " for skeleton, drawn for model]",
        ),
    ] = None,
    char: Annotated[
        str | None,
        typer.Option(
            "--char", help="The character the image shows: its reference strokes are used."
        ),
    ] = None,
    script: Annotated[
        str | None,
        typer.Option(
            "--script",
            help="auto, hanzi, latin or other: how the skeleton reads the glyph (auto: from"
            " --char/--text, else from the image)  \\[default: auto]",
            show_default=False,
        ),
    ] = None,
    reference: Annotated[
        bool,
        typer.Option(
            "--reference/--no-reference",
            help="Use a known character's reference strokes (hanzi-writer-data), falling back"
            " to the skeleton where there are none or they do not fit.",
        ),
    ] = True,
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
    executor: Annotated[
        str,
        typer.Option(
            "--executor",
            callback=_check_executor,
            help="Batch: local (processes here) or ray (pip install 'calli\\[ray]').",
        ),
    ] = "local",
    ray_address: Annotated[
        str | None,
        typer.Option(
            "--ray-address", help="With --executor ray: a cluster's address; default: a local Ray."
        ),
    ] = None,
    rerun: Rerun = None,
) -> None:
    """Recover ordered strokes from glyph images: writes calli.strokes v2.

    [dim]calli decompose glyph.png > strokes.json[/dim]
    [dim]calli decompose scans/ -o strokes/ --workers 2[/dim]
    [dim]calli decompose --font gkai00mp.ttf --text 永字八法 -o yong/[/dim]
    """
    with handled():
        from calli import batch, fonts, formats
        from calli.decompose.methods import make
        from calli.errors import InputError, UsageError
        from calli.io import check_output
        from calli.pipeline import spec_of

        if char is not None and len(char) != 1:
            raise UsageError(f"--char takes one character, not {char!r}")
        if char is not None and font is not None:
            raise UsageError("--char names the character of an image; --font knows its own")
        known = char is not None or font is not None  # the character of each glyph is known
        if method is None:
            from calli.decompose.spec import DEFAULT_METHOD, DEFAULT_ORDER

            method = "reference" if known and reference else DEFAULT_METHOD
            if method == DEFAULT_METHOD and order is None:
                order = DEFAULT_ORDER
        # A bare method name is fitted unless --no-fit; a spec string says it all itself.
        bare = "+" not in method
        spec = spec_of(method, weights, fit if fit is not None else (True if bare else None), order)
        spec = spec.with_options(script=script)
        if font is None and (text or charset):
            raise UsageError("--text and --charset go with --font")
        if font is not None and inputs:
            raise UsageError("give images or --font, not both")
        if font is not None and bool(text) == bool(charset):
            raise UsageError("with --font, give either --text or --charset")
        inputs = inputs or (["-"] if font is None else [])
        if len(inputs) == 1 and inputs[0] != "-" and not Path(inputs[0]).exists():
            raise InputError(f"{inputs[0]}: no such file or folder")
        out = Path(output)
        _check_batch_plumbing(inputs, font, text, output, executor, ray_address)
        single_font = font is not None and font.is_file() and text and len(text) == 1
        single_image = (
            font is None and len(inputs) == 1 and (inputs[0] == "-" or Path(inputs[0]).is_file())
        )
        if (single_font or single_image) and not (output != "-" and out.is_dir()):
            check_output(output, tuple(inputs))  # before the work, not after it
            run = make(spec)
            if single_font:
                job = batch.Job(f"{font.name}:{text}", out, font=font, char=text)
                grey, source = batch.load_job_image(job, size), job.name
            else:
                from calli.io import read_image

                grey, source = read_image(inputs[0]), inputs[0]
            char = text if single_font else char
            steps = None
            if rerun:  # with the model, its steps too
                strokes, steps = run.trace(grey, source=source, char=char)
            else:
                strokes = run(grey, source=source, char=char)
            if rerun:
                _record_decompose(strokes, grey, rerun, steps)
            from calli.io import write_atomic

            write_atomic(output, formats.dumps(strokes), inputs=tuple(inputs))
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
            jobs = batch.font_jobs(files, chars_for, out, size)
        else:
            jobs = batch.image_jobs([Path(i) for i in inputs], out)
        if not jobs:
            raise InputError("nothing to decompose: no image files found")
        out.mkdir(parents=True, exist_ok=True)
        report = _run_with_progress(jobs, spec, workers, resume, executor, ray_address)
        log(
            f"{len(report.done)} decomposed, {len(report.skipped)} already done, "
            f"{len(report.failed)} failed → {out}"
        )
        if spec.method == "reference":
            log(_reference_summary([j.out for j in jobs]))
        if report.failed:
            for name, why in report.failed:
                sys.stderr.write(f"  failed: {name}: {why}\n")
            raise fail(f"{len(report.failed)} of {len(jobs)} glyphs failed (listed above)")


def _reference_summary(outputs: list[Path]) -> str:
    """How many glyphs got their reference strokes, how many fell back and why."""
    import json
    from collections import Counter

    kinds: Counter = Counter()
    for path in outputs:
        try:
            why = json.loads(path.read_text(encoding="utf-8"))["provenance"].get("fallback")
        except (OSError, ValueError, KeyError):
            continue  # failed glyphs are listed apart
        kinds["reference" if why is None else why.split(":")[1].strip()] += 1
    ref = kinds.pop("reference", 0)
    rest = ", ".join(f"{n} {why}" for why, n in kinds.most_common())
    return f"known characters: {ref} with reference strokes" + (
        f", fell back to the skeleton: {rest}" if rest else ""
    )


def _check_batch_plumbing(inputs, font, text, output, executor, ray_address) -> None:
    """What can be refused before any work: --ray-address alone, a missing single input, an output
    that would overwrite an input or lies in a missing folder."""
    import os

    from calli.errors import InputError

    if ray_address and executor != "ray":
        raise fail("--ray-address goes with --executor ray", 2)
    if output == "-":
        return
    out = Path(output)
    for src in inputs:
        if src != "-" and out.exists() and Path(src).exists() and os.path.samefile(src, out):
            what = "folder" if out.is_dir() else "file"
            raise InputError(f"{out}: refusing to overwrite the input {what}; choose another -o")
    single = (font is not None and text and len(text) == 1) or (
        font is None and len(inputs) == 1 and (inputs[0] == "-" or Path(inputs[0]).is_file())
    )
    if single and not out.is_dir() and not (out.parent if str(out.parent) else Path(".")).is_dir():
        raise InputError(f"{out}: the folder {out.parent} does not exist")


def _run_with_progress(jobs, spec, workers, resume, executor, ray_address):
    from rich.progress import TextColumn, TimeRemainingColumn

    from calli.batch import run_batch

    after = (TimeRemainingColumn(), TextColumn("{task.description}"))
    with _progress(TextColumn("decompose"), after=after) as bar:
        task = bar.add_task("", total=len(jobs))
        return run_batch(
            jobs,
            str(spec),
            workers=workers,
            resume=resume,
            progress=lambda name: bar.update(task, advance=1, description=name[-40:]),
            executor=executor,
            ray_address=ray_address,
        )


def _record_decompose(strokes, grey, path: Path, steps: list[dict] | None = None) -> None:
    """The input glyph; with the model, on the ``step`` timeline, the canvas the steps have
    drawn so far (the model's own strokes, before snapping and fitting), the step's window, its
    curve and its round; then the canvas after each final stroke on the ``stroke`` timeline."""
    from dataclasses import replace

    import numpy as np

    from calli.formats import Stroke
    from calli.geometry import sample_stroke
    from calli.record import Recorder
    from calli.render import ink, record_strokes

    with Recorder(path, "decompose") as rec:
        rec.image("input", (np.asarray(grey) * 255).astype(np.uint8))
        h, w = strokes.canvas.height_px, strokes.canvas.width_px
        canvas = np.zeros((h, w), np.float32)
        for i, s in enumerate(steps or []):
            rec.set_step("step", i + 1)
            if s["segment"] is not None:
                one = Stroke((s["segment"],))
                canvas = np.maximum(canvas, ink(replace(strokes, strokes=(one,))))
                rec.strips("steps/curve", [sample_stroke(one, 1.0)[:, :2]])
            rec.image("steps/canvas", (255 - 255 * canvas).astype(np.uint8))
            x0, y0, x1, y1 = s["window"]
            box = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1], [x0, y0]])
            rec.strips("steps/window", [box])
            rec.scalar("steps/round", s["round"] + 1)
        record_strokes(rec, strokes)


@app.command()
def refine(
    source: In = "-",
    tool: Tool = "brush",
    output: Out = "-",
    weights: Annotated[
        str | None, typer.Option("--weights", help="Policy weights; default: the shipped one.")
    ] = None,
    finetune: Annotated[
        int,
        typer.Option(
            "--finetune",
            min=0,
            help="Continue SAC on this glyph for N steps, keeping the result only if it is "
            "better. Slow (on a shared 2-core machine 20-60 s a glyph for N = 2000, 3-7 "
            "minutes for 20000) and, measured on held-out glyphs, it gained nothing: N = 2000 "
            "for every tool (and for this release's brush and fude policies), 20000 for the "
            "brush and the fude pen (the release before's policies).",
        ),
    ] = 0,
    seed: Annotated[int, typer.Option("--seed", help="Seed for --finetune.")] = 0,
    rerun: Rerun = None,
) -> None:
    """Adapt coarse strokes (a glyph or a page) to a writing tool: writes calli.trajectory v2.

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
        if strokes.page is not None:  # a page from calli compose: glyph by glyph
            from calli.compose import refine_page

            n = len(strokes.page.glyphs)
            with _progress_bar("glyphs", n) as step:
                traj = refine_page(
                    strokes,
                    tool,
                    policy=policy,
                    finetune_steps=finetune,
                    seed=seed,
                    progress=lambda i, total: step(i, total),
                )
                step(n, n)
        else:
            from contextlib import nullcontext

            bar = _progress_bar("finetune", finetune) if finetune else nullcontext(None)
            with Recorder(rerun, "refine") as rec, bar as step:  # no rich import without a bar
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
    """Draw a strokes or trajectory file (a glyph or a page), or an SVG, as PNG, SVG or G-code.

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
        from calli.plan import load_renderable

        obj = load_renderable(source)  # a calli file, or an SVG as `calli write` reads it
        for note in obj.extra.get("notes", []) if isinstance(obj, formats.Strokes) else []:
            log(f"{source}: {note}")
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
    from calli.record import Recorder
    from calli.render import record_strokes

    with Recorder(path, "render") as rec:
        record_strokes(rec, obj, size)


@app.command()
def validate(source: In = "-") -> None:
    """Check any calli file against its schema; print its format and version, or the first error."""
    with handled():
        from calli import formats

        raw = formats.read_source(source)
        obj = formats.loads(raw, str(source))
        now = formats.CURRENT[obj.format]
        was = formats.parse_json(raw, str(source)).get("version")
        read_as = f" (read as v{now})" if was != now else ""
        typer.echo(f"{obj.format} v{was}{read_as}: valid, {_describe(obj)}")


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
