"""Long jobs: train and bench."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

from calli.cli._base import (
    Rerun,
    Tool,
    _progress,
    _progress_bar,
    _read_text,
    app,
    fail,
    handled,
    log,
)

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

        from calli.bench import run as bench_run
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
                evaluate=lambda w: bench_run.evaluate_weights(w, limit=cfg.eval_limit),
            )
        log(f"weights: {path}")


@train_app.command("order")
def train_order(
    out: Annotated[Path, typer.Option("--out", help="Run folder (examples, checkpoints).")] = Path(
        "runs/order"
    ),
    glyphs: Annotated[
        int | None,
        typer.Option("--glyphs", min=10, help="train_5000 characters [4000]."),
    ] = None,
    epochs: Annotated[int | None, typer.Option("--epochs", min=1)] = None,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    resume: Annotated[bool, typer.Option("--resume/--no-resume")] = True,
) -> None:
    """Train the learned stroke order (the +learned of every spec) on hanzi-writer-data medians."""
    with handled():
        from dataclasses import replace

        from calli.bench.train_order import OrderConfig, train

        given = {"glyphs": glyphs, "epochs": epochs}
        cfg = replace(OrderConfig(seed=seed), **{k: v for k, v in given.items() if v is not None})
        path = train(cfg, out, resume=resume, log=log)
        log(f"weights: {path} (copy it and its .json card to weights/ to ship them)")


@train_app.command("seg")
def train_seg(
    out: Annotated[Path, typer.Option("--out", help="Run folder (examples, checkpoints).")] = Path(
        "runs/seg"
    ),
    glyphs: Annotated[int, typer.Option("--glyphs", min=10, help="train_5000 characters.")] = 4000,
    epochs: Annotated[int, typer.Option("--epochs", min=1)] = 60,
    seed: Annotated[int, typer.Option("--seed")] = 1,
    composites: Annotated[
        int, typer.Option("--composites", min=0, help="Synthetic compounds of the characters.")
    ] = 0,
    print_faces: Annotated[
        str,
        typer.Option(
            "--print-faces", help="Comma-separated print faces for a print member (seg-v4)."
        ),
    ] = "",
    print_glyphs: Annotated[
        int, typer.Option("--print-glyphs", min=0, help="Training characters per print face.")
    ] = 800,
    ensemble_with: Annotated[
        str, typer.Option("--ensemble-with", help="Weights shipped beside the new model.")
    ] = "seg-v4",
    members: Annotated[
        int, typer.Option("--members", min=1, help="Brush members (seeds seed, seed+1, ...).")
    ] = 2,
    complex_renders: Annotated[
        int, typer.Option("--complex-renders", min=1, help="Renders of each complex character.")
    ] = 1,
    hold_out_complex: Annotated[
        bool, typer.Option("--hold-out-complex/--no-hold-out-complex")
    ] = False,
    matched_labels: Annotated[
        bool,
        typer.Option(
            "--matched-labels/--nearest-labels",
            help="Label pieces by the medians' paths over the skeleton (seg-v5) or the nearest.",
        ),
    ] = True,
    grid: Annotated[
        bool, typer.Option("--grid/--no-grid", help="Read the ink around each decision.")
    ] = True,
    resume: Annotated[bool, typer.Option("--resume/--no-resume")] = True,
) -> None:
    """Train the learned segmentation (junction pairs, corner cuts) on hanzi-writer-data."""
    with handled():
        from calli.bench.train_seg import SegConfig, train
        from calli.sources import font_key

        # the training looks faces up by key; an unknown one fails here, before any work
        faces = tuple(font_key(f) for f in print_faces.split(",") if f.strip())
        cfg = SegConfig(
            glyphs=glyphs,
            epochs=epochs,
            seed=seed,
            composites=composites,
            print_faces=faces,
            print_glyphs=print_glyphs,
            ensemble_with=ensemble_with,
            members=members,
            complex_renders=complex_renders,
            hold_out_complex=hold_out_complex,
            matched_labels=matched_labels,
            context_grid=grid,
        )
        path = train(cfg, out, resume=resume, log=log)
        log(f"weights: {path} (copy it and its .json card to weights/ to ship them)")


@train_app.command("refine")
def train_refine(
    tool: Tool = "brush",
    out: Annotated[Path, typer.Option("--out", help="Run folder (checkpoints, logs).")] = Path(
        "runs/refine"
    ),
    config: Annotated[
        Path | None,
        typer.Option(
            "--config", help="SACSettings JSON (default: the shipped policy's, from its card)."
        ),
    ] = None,
    manifest: Annotated[str, typer.Option("--manifest", help="Training manifest.")] = "train_1000",
    coarse: Annotated[
        str | None,
        typer.Option(
            "--coarse", help="Decompose spec that gives the coarse strokes (default: the default)."
        ),
    ] = None,
    glyphs: Annotated[int | None, typer.Option("--glyphs", min=1, help="Use the first N.")] = None,
    seed: Annotated[int, typer.Option("--seed")] = 0,
    minutes: Annotated[float | None, typer.Option("--minutes", min=0.05)] = None,
    steps: Annotated[int | None, typer.Option("--steps", min=1, help="Total env steps.")] = None,
) -> None:
    """Train one tool's SAC policy across many glyphs of a training manifest."""
    with handled():
        from dataclasses import replace

        from calli.decompose.methods import make
        from calli.refine.sac import SACSettings, shipped_settings, train_policy, training_glyphs
        from calli.settings import settings_from

        settings = (
            settings_from(SACSettings, _read_text(config), strict=True)
            if config
            else shipped_settings(tool)
        )
        if steps:
            settings = replace(settings, total_steps=steps)
        from calli.decompose.spec import DEFAULT

        decomposer = make(coarse or DEFAULT)
        log(f"decomposing the {manifest} glyphs with {decomposer.spec} …")
        cache = out / "coarse" / decomposer.spec.name
        data = training_glyphs(decomposer, manifest, glyphs, cache=cache)
        with _progress_bar(f"train {tool}", settings.total_steps) as step:
            path = train_policy(
                tool, data, settings, seed, out / tool, progress=step, max_minutes=minutes
            )
        log(f"policy: {path}")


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
            help="gt, sorted-gt, or a decompose spec: skeleton, skeleton+fit, learned+fit,"
            " reference+fit, model+fit, model+fit+rules (writing-rule order), model+fit:WEIGHTS"
            " (repeatable).  \\[default: the default method first, then reference+fit, the"
            " other methods that need no torch, and gt]",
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

        methods = method or bench_run.default_methods()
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
        console = Console(highlight=False, width=None if sys.stdout.isatty() else 160)
        console.print(table)
        headers, rows = bench_run.census_rows(report)
        census = Table(title="error census (strokes, all glyphs)", title_justify="left")
        for i, h in enumerate(headers):
            census.add_column(h, justify="left" if i == 0 else "right")
        for r in rows:
            census.add_row(*r)
        console.print(census)
        if output:
            write_atomic(output, json.dumps(bench_run.report_json(report), indent=1) + "\n")
            log(f"wrote {output}")
        if sheet:
            bench_run.contact_sheet(report, sheet)
            log(f"wrote {sheet}")


def _bench_with_progress(bench_run, methods, set_name, limit):
    from rich.progress import TextColumn

    with _progress(TextColumn("{task.description}")) as bar:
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
