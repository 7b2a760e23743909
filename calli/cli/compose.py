"""``calli compose``: a text laid out on a page, one strokes file for the whole text."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from calli.cli._base import Calib, Out, _load_calibration, _progress, app, handled, log
from calli.cli._base import parse_length_mm as _length


def parse_page_mm(text: str) -> tuple[float, float]:
    """'210x297mm', '100x100' (mm), '8x10in'."""
    t = text.strip().lower().replace("×", "x")
    unit = next((u for u in ("mm", "cm", "in") if t.endswith(u)), "mm")
    parts = t[: -len(unit)].split("x") if t.endswith(unit) else t.split("x")
    if len(parts) != 2:
        raise typer.BadParameter(f"--page takes WxH, e.g. 210x297mm; got {text!r}")
    return (_length(parts[0] + unit), _length(parts[1] + unit))


@app.command()
def compose(
    font: Annotated[Path, typer.Option("--font", help="The font to draw the glyphs from.")],
    text: Annotated[str, typer.Option("--text", help="The text; a newline starts a new line.")],
    output: Out = "-",
    layout: Annotated[
        str,
        typer.Option(
            "--layout",
            help="columns (top to bottom, right to left), rows, or auto (rows for Latin text).",
        ),
    ] = "auto",
    page: Annotated[
        str | None,
        typer.Option("--page", help="Page size WxH, e.g. 210x297mm (default: the calibration's)."),
    ] = None,
    calibration: Calib = None,
    glyph_size: Annotated[
        str, typer.Option("--glyph-size", help="Side of a glyph's em square, e.g. 40mm.")
    ] = "40mm",
    spacing: Annotated[
        str, typer.Option("--spacing", help="Gap between glyphs of a column (row).")
    ] = "4mm",
    line_spacing: Annotated[
        str, typer.Option("--line-spacing", help="Gap between columns (rows).")
    ] = "8mm",
    margin: Annotated[str, typer.Option("--margin", help="Page margin.")] = "15mm",
    method: Annotated[
        str | None, typer.Option("--method", "-m", help="Decompose method (as calli decompose).")
    ] = None,
) -> None:
    """Lay a text out on a page and decompose each glyph: writes one calli.strokes v2 page.

    [dim]calli compose --font gkai00mp.ttf --text 永字八法 --page 100x100mm -o page.json[/dim]
    [dim]calli refine page.json -t fude | calli write - -p PORT -c cal.json[/dim]
    """
    # Usage errors (exit 2) before any work: click reports a BadParameter raised here.
    page_mm = parse_page_mm(page) if page is not None else None
    glyph_mm = _length(glyph_size)
    gaps = [_gap(v, w) for v, w in ((spacing, "--spacing"), (line_spacing, "--line-spacing"))]
    margin_mm = _gap(margin, "--margin")
    with handled():
        from calli import formats
        from calli.compose import Layout
        from calli.compose import compose as run
        from calli.errors import InputError
        from calli.io import write_atomic

        if page_mm is None:
            cal = _load_calibration(calibration, required=False)
            if cal is None:
                raise InputError("give --page WxH (e.g. 210x297mm) or --calibration CAL.json")
            page_mm = (cal.page_width_mm, cal.page_height_mm)
        spec = Layout(
            page_mm=page_mm,
            glyph_mm=glyph_mm,
            spacing_mm=gaps[0],
            line_mm=gaps[1],
            margin_mm=margin_mm,
            direction=layout,
        )
        from rich.progress import TextColumn

        with _progress(TextColumn("glyph {task.description}")) as bars:
            task = bars.add_task("", total=max(1, len(text)))

            def step(i: int, n: int, char: str) -> None:
                bars.update(task, completed=i, total=n, description=char)

            strokes = run(text, font, spec, method=method, progress=step)
        write_atomic(output, formats.dumps(strokes))
        if output != "-":
            glyphs = len(strokes.page.glyphs)
            w, h = page_mm
            log(f"wrote {output} ({glyphs} glyphs, {len(strokes.strokes)} strokes, {w:g}×{h:g} mm)")


def _gap(text: str, what: str) -> float:
    """A length that may be zero."""
    if text.strip().rstrip("mcin").strip() in ("0", "0.0"):
        return 0.0
    try:
        return _length(text)
    except typer.BadParameter:
        raise typer.BadParameter(f"{what}: {text!r} is not a length such as 4mm") from None
