"""The ``calli`` command line: one thin command per stage.

Each command parses options, makes one library call and prints. Heavy libraries (torch, cv2,
tianshou, rerun) are imported inside the commands that need them, so ``calli --help`` is instant.
This package is the only place that imports typer and rich: ``_base`` holds the app and the
conventions, and each module registers its commands on it in pipeline order.
"""

import typer

from calli.cli._base import app

# Importing a module registers its commands; --help lists them in this order.
# isort: off
from calli.cli import stages  # noqa: F401
from calli.cli import compose  # noqa: F401
from calli.cli import robot  # noqa: F401
from calli.cli import jobs  # noqa: F401
from calli.cli import export  # noqa: F401

# isort: on

__all__ = ["app", "main"]


def main() -> None:
    """The console script: every usage error is one line on stderr and exit code 2."""
    import sys

    from calli.cli._base import state

    usage_error = typer.BadParameter.__mro__[1]  # click's UsageError, which typer vendors
    try:
        code = _only_the_command(sys.argv[1:])(prog_name="calli", standalone_mode=False)
    except usage_error as e:
        if state.debug:
            raise
        where = f"; see `{e.ctx.command_path} --help`" if getattr(e, "ctx", None) else ""
        sys.stderr.write(f"calli: error: {e.format_message().rstrip('.')}{where}\n")
        sys.exit(2)
    except typer.Abort:
        sys.stderr.write("calli: error: interrupted\n")
        sys.exit(130)
    except typer.TyperException as e:  # click's other exceptions: their own one-line message
        sys.stderr.write(f"calli: error: {e.format_message()}\n")
        sys.exit(getattr(e, "exit_code", 1))
    sys.exit(code if isinstance(code, int) else 0)


def _only_the_command(args: list[str]) -> typer.Typer:
    """The app with only the command (or command group) that ``args`` name, so that typer builds
    that one alone: building all of them costs ~0.05 s of every call. ``calli`` alone, its
    --help or --version, and a name that is no command (click's error lists the commands) get
    the whole app; the options before the command are the app's own flags."""
    import copy

    from typer.main import get_command_name

    rest = list(args)
    while rest and rest[0] in ("--debug", "--quiet", "-q"):
        rest.pop(0)
    if not rest or rest[0].startswith("-"):
        return app
    name = rest[0]
    one = copy.copy(app)
    one.registered_commands = [
        c
        for c in app.registered_commands
        if (c.name or get_command_name(c.callback.__name__)) == name
    ]
    one.registered_groups = [
        g for g in app.registered_groups if (g.name or g.typer_instance.info.name) == name
    ]
    return one if one.registered_commands or one.registered_groups else app
