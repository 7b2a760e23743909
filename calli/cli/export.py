"""``calli export``: strokes into other programs' formats."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from calli.cli._base import app, fail, handled, log

export_app = typer.Typer(
    help="Write strokes in another program's format (hanzi-writer).", no_args_is_help=True
)
app.add_typer(export_app, name="export")


@export_app.command("hanzi-writer")
def hanzi_writer(
    sources: Annotated[
        list[Path],
        typer.Argument(
            help="Strokes files (calli decompose output).", metavar="STROKES", show_default=False
        ),
    ],
    out_dir: Annotated[
        Path, typer.Option("--output", "-o", help="Folder for the <char>.json files.")
    ],
    char: Annotated[
        str | None,
        typer.Option(
            "--char",
            help="The character (one input only; default: what decompose recorded, a font "
            "job's 'font:字' source, or a U+XXXX file name).",
        ),
    ] = None,
) -> None:
    """Write hanzi-writer character data: one <char>.json per glyph, in its 1024 box.

    [dim]calli decompose --font ukai.ttc --text 永 -o out/[/dim]
    [dim]calli export hanzi-writer out/*.json -o hw/[/dim]
    """
    with handled():
        from calli import formats
        from calli.errors import CalliError
        from calli.export import character_of, write_hanzi_writer

        if char is not None and len(char) != 1:
            raise fail(f"--char {char!r}: give exactly one character", 2)
        if char is not None and len(sources) > 1:
            raise fail("--char names one character: give one strokes file with it", 2)
        if out_dir.exists() and not out_dir.is_dir():
            raise fail(f"{out_dir}: exists and is not a folder")
        out_dir.mkdir(parents=True, exist_ok=True)
        bad, done = [], 0
        for src in sources:
            try:
                strokes = formats.load_as(str(src), formats.Strokes)
                ch = char or character_of(strokes, str(src))
                path = write_hanzi_writer(strokes, out_dir, ch)
                done += 1
                if len(sources) == 1:
                    log(f"wrote {path} ({len(strokes.strokes)} strokes)")
            except (CalliError, OSError) as e:
                if len(sources) == 1:
                    raise
                bad.append(f"{src}: {e}")
        if len(sources) > 1:
            log(f"wrote {done} of {len(sources)} characters to {out_dir}")
        for line in bad:
            log(f"  failed: {line}")
        if bad:
            raise typer.Exit(1)
