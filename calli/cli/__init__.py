"""The ``calli`` command line: one thin command per stage.

Each command parses options, makes one library call and prints. Heavy libraries (torch, cv2,
tianshou, rerun) are imported inside the commands that need them, so ``calli --help`` is instant.
This package is the only place that imports typer and rich: ``_base`` holds the app and the
conventions, and each module registers its commands on it in pipeline order.
"""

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
    app(prog_name="calli")
