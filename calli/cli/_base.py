"""The ``calli`` command line: the app, its conventions and the helpers every command shares.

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


def _flags_show_no_type() -> None:
    """typer's help prints ``<bool>`` beside every flag (``--help`` too): a flag takes no value,
    so its type column stays empty."""
    from typer import core

    shown = core.TyperOption.display_type_rich

    def display_type_rich(self, ctx):
        if getattr(self, "is_flag", False) and self.metavar is None:
            return None
        return shown(self, ctx)

    core.TyperOption.display_type_rich = display_type_rich


_flags_show_no_type()


def _plain_values_without_pydantic() -> None:
    """typer checks every option value with a pydantic TypeAdapter, and importing pydantic
    costs ~0.15 s, a third of a one-glyph ``calli refine``. A plain string, or a whole number
    or decimal written out in digits within the option's min/max, gets here the value the
    adapter would give; anything else (a bad or out-of-range value, a path, a list) still
    goes to typer's adapter, so every error message stays typer's own."""
    import re

    from typer import core

    built = getattr(getattr(core, "_TyperParameter", None), "get_runtime_param", None)
    if built is None:  # another typer than the 0.29 this reads: leave it as it is
        return
    whole, decimal = re.compile(r"-?[0-9]+"), re.compile(r"-?[0-9]+(\.[0-9]+)?")

    def plain(desc, value):
        info, kind = desc.parameter_info, desc.annotation
        if info.parser is not None or desc.file_annotation is not None or info.clamp:
            return None
        if kind is str:
            return value if type(value) is str else None
        if kind is int:
            v = value if type(value) is int else None
            if type(value) is str and whole.fullmatch(value):
                v = int(value)
        elif kind is float:
            v = float(value) if type(value) in (int, float) else None
            if type(value) is str and decimal.fullmatch(value):
                v = float(value)
        else:
            return None
        if v is None or (info.min is not None and v < info.min):
            return None
        return None if info.max is not None and v > info.max else v

    class Plain:
        """Answers plain values itself and hands the rest to typer's runtime param."""

        @staticmethod
        def coerce(value, param, ctx):
            many = param.multiple or param.nargs == -1
            if value is None:  # as typer's RuntimeParam.coerce, without building the adapter
                return () if many else None
            try:
                v = plain(param.type_descriptor, value) if not many and param.nargs == 1 else None
            except AttributeError:  # typer's internals moved: its own adapter decides
                v = None
            return v if v is not None else built(param).coerce(value, param=param, ctx=ctx)

    core._TyperParameter.get_runtime_param = lambda self: Plain


_plain_values_without_pydantic()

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
    """A line for the user on stderr (never stdout, which pipes carry). Without rich markup
    (no ``[``) it is written as it is: importing rich costs ~0.05 s of a short command."""
    if state.quiet:
        return
    if "[" in msg:
        _console().print(msg)
    else:
        sys.stderr.write(msg + "\n")
        sys.stderr.flush()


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
    except typer.BadParameter as e:  # an option value checked inside the command
        if state.debug:
            raise
        raise fail(e.format_message(), 2) from None
    except CalliError as e:
        if state.debug:
            raise
        raise fail(str(e), e.exit_code) from None
    except KeyboardInterrupt:
        raise fail("interrupted", 130) from None
    except BrokenPipeError:  # `calli … | head`: the reader left; end quietly, as cat does
        _quiet_stdout()
        raise typer.Exit(141) from None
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


def _quiet_stdout() -> None:
    """Point stdout at /dev/null, so that the interpreter's last flush cannot fail again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


def _silence_others() -> None:
    """--quiet: third-party warnings and log records (fontTools' "too much 'glyf' table
    data", numba, tianshou) stay off stderr too."""
    import logging
    import warnings

    warnings.simplefilter("ignore")
    logging.disable(logging.WARNING)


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
    if quiet:
        _silence_others()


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


def _check_tool(tool: str) -> str:
    from calli.utensils import TOOLS

    if tool not in TOOLS:
        raise typer.BadParameter(f"{tool!r} is not a tool; choose {', '.join(TOOLS)}")
    return tool


Tool = Annotated[
    str, typer.Option("--tool", "-t", callback=_check_tool, help="brush, fude or marker.")
]


def _progress(*columns, after=(), transient: bool = True, disable: bool = False):
    """A rich Progress on stderr: ``columns``, a bar, done/total, then ``after``.

    --quiet hides it, and so does ``disable``.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress

    return Progress(
        *columns,
        BarColumn(),
        MofNCompleteColumn(),
        *after,
        console=_console(),
        transient=transient,
        disable=state.quiet or disable,
    )


@contextmanager
def _progress_bar(label: str, total: int):
    """A rich bar on stderr; yields ``step(done, total, scores)``. Silent when total is 0."""
    from rich.progress import TextColumn

    description = TextColumn("{task.description}")
    with _progress(TextColumn(label), after=(description,), disable=total <= 0) as bar:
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


def _read_text(path: Path) -> str:
    from calli.errors import InputError

    if not path.is_file():
        raise InputError(f"{path}: no such file")
    return path.read_text(encoding="utf-8")
