"""The journal of a write: which strokes are finished, and the queue indices of each, so that
a run cut off by a disconnect resumes without redrawing a finished stroke. Updates are atomic.
"""

from __future__ import annotations

import hashlib
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING

from calli.errors import InputError

if TYPE_CHECKING:
    from calli.robot.motion import MotionPlan


def file_sha256(path: str | Path) -> str:
    """SHA-256 of a file, for the journal's record of what was being written."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _ranges(indices: list[int]) -> list[list[int]]:
    out: list[list[int]] = []
    for i in indices:
        if out and i == out[-1][1] + 1:
            out[-1][1] = i
        else:
            out.append([i, i])
    return out


class Journal:
    """What has been written, in a JSON file rewritten atomically after every stroke.

    It records the checksums of the source and of the plan (a resume of anything else is
    refused), the strokes finished, and the queue indices the robot returned for each stroke
    sent, so that after a disconnect the robot's current index tells whether the interrupted
    stroke in fact finished.
    """

    FORMAT = "calli.journal"

    def __init__(self, path: str | Path, doc: dict) -> None:
        self.path, self.doc = Path(path), doc

    @classmethod
    def create(
        cls, path: str | Path, plan: MotionPlan, *, source_sha256: str | None = None
    ) -> Journal:
        """A fresh journal for ``plan`` (replacing any old one), saved at once."""
        doc = {
            "format": cls.FORMAT,
            "version": 1,
            "source": plan.source,
            "source_sha256": source_sha256,
            "plan_sha256": plan.checksum(),
            "strokes": len(plan.strokes),
            "completed": [],
            "sent": {},
            "interrupted": None,
        }
        journal = cls(path, doc)
        journal.save()
        return journal

    @classmethod
    def load(cls, path: str | Path) -> Journal:
        try:
            doc = json.loads(Path(path).read_text("utf-8"))
        except FileNotFoundError:
            raise InputError(f"{path}: no journal to resume from") from None
        except (OSError, ValueError) as e:
            raise InputError(f"{path}: not a readable journal ({type(e).__name__})") from None
        if not isinstance(doc, dict) or doc.get("format") != cls.FORMAT:
            raise InputError(f"{path}: not a calli journal")
        return cls(path, doc)

    @classmethod
    def open(
        cls,
        path: str | Path,
        plan: MotionPlan,
        *,
        resume: bool,
        source_sha256: str | None = None,
    ) -> Journal:
        """The journal to run ``plan`` with: the existing one, verified, when resuming."""
        if not resume:
            return cls.create(path, plan, source_sha256=source_sha256)
        journal = cls.load(path)
        journal.verify(plan, source_sha256)
        return journal

    def verify(self, plan: MotionPlan, source_sha256: str | None = None) -> None:
        """Refuse to resume a different plan (another file, size, place or calibration)."""
        if self.doc.get("plan_sha256") != plan.checksum():
            raise InputError(
                f"{self.path}: the journal was written for a different plan (file, --size, "
                "--at or calibration changed); start again without --resume"
            )
        known = self.doc.get("source_sha256")
        if source_sha256 and known and known != source_sha256:
            raise InputError(f"{self.path}: the journal was written for a different file")

    @property
    def completed(self) -> frozenset[int]:
        return frozenset(int(i) for i in self.doc["completed"])

    @property
    def interrupted(self) -> int | None:
        return self.doc.get("interrupted")

    def indices(self, stroke: int) -> list[int]:
        ranges = self.doc["sent"].get(str(stroke), {}).get("indices", [])
        return [i for a, b in ranges for i in range(a, b + 1)]

    def fully_sent(self, stroke: int) -> bool:
        return bool(self.doc["sent"].get(str(stroke), {}).get("complete", False))

    def note_sent(self, stroke: int, indices: list[int], *, complete: bool) -> None:
        """The queue indices of a stroke's commands; ``complete`` once its lift is queued."""
        self.doc["sent"][str(stroke)] = {"indices": _ranges(indices), "complete": complete}
        self.doc["interrupted"] = stroke
        if self.doc.get("unfinished") is not None and self.doc["unfinished"] != stroke:
            self.doc["unfinished"] = None
        self.save()

    def note_unfinished(self, stroke: int) -> None:
        """calli stopped the arm in this stroke (an alarm, Ctrl-C): a resume redraws it."""
        self.doc["interrupted"] = stroke
        self.doc["unfinished"] = stroke
        self.save()

    def known_unfinished(self, stroke: int) -> bool:
        return self.doc.get("unfinished") == stroke

    @property
    def pending(self) -> bool:
        """An earlier run stopped before every stroke was finished."""
        return len(self.doc.get("completed", [])) < int(self.doc.get("strokes", 0))

    def note_completed(self, stroke: int) -> None:
        if stroke not in self.completed:
            self.doc["completed"] = sorted([*self.doc["completed"], stroke])
        if self.doc.get("interrupted") == stroke:
            self.doc["interrupted"] = None
        if self.doc.get("unfinished") == stroke:
            self.doc["unfinished"] = None
        self.save()

    def save(self) -> None:
        from calli.io import write_atomic

        self.doc["updated"] = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())
        write_atomic(self.path, json.dumps(self.doc, indent=1) + "\n")
