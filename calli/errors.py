"""Typed errors. The library raises these; only the CLI turns them into messages and exit codes."""

from __future__ import annotations


class CalliError(Exception):
    """Base of every error calli reports to a user. Its message is one line."""

    exit_code = 1


class InputError(CalliError):
    """A file, image or argument that calli cannot use (missing, empty, corrupt, wrong type)."""


class UsageError(InputError):
    """Options that contradict each other or name nothing calli knows (exit code 2)."""

    exit_code = 2


class FormatError(InputError):
    """A calli JSON file that fails validation. ``path`` is the JSON path of the first bad field."""

    def __init__(self, message: str, path: str = "") -> None:
        self.path = path
        super().__init__(f"{path}: {message}" if path else message)


class VersionError(FormatError):
    """A calli file written by a newer calli than this one."""


class ModelError(CalliError):
    """Missing or incompatible weights, or a model that cannot run on this input."""


class RobotError(CalliError):
    """Anything that goes wrong while talking to a robot or plotter."""


class RobotTimeout(RobotError):
    """No (complete) reply arrived in time, after the retries."""


class CorruptReply(RobotError):
    """A reply arrived but its checksum, id or length is wrong."""


class RobotAlarm(RobotError):
    """The robot raised an alarm; ``codes`` lists the alarm bit numbers."""

    def __init__(self, message: str, codes: tuple[int, ...] = ()) -> None:
        self.codes = tuple(codes)
        super().__init__(message)


class PortError(RobotError):
    """A serial port that does not exist or cannot be opened."""


class UnreachableError(RobotError):
    """A planned point lies outside what the robot can reach safely. Raised before any motion."""
