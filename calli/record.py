"""The one Rerun recorder every stage uses to log intermediate canvases to a ``.rrd`` file.

No viewer is started; open the file later with ``rerun FILE.rrd``. A disabled recorder (no path)
costs nothing and never imports rerun.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


class Recorder:
    """Log images, line strips and scalars on named timelines.

    Use as a context manager so that the file is closed and its footer written::

        with Recorder("out.rrd", "render") as rec:
            rec.set_step("stroke", 3)
            rec.image("canvas", img)
    """

    def __init__(
        self, path: str | Path | None, application: str = "calli", recording_id: str | None = None
    ):
        self.path = Path(path) if path else None
        self.application = application
        self.recording_id = recording_id or application
        self._rec = None

    @property
    def enabled(self) -> bool:
        return self.path is not None

    def __enter__(self) -> Recorder:
        if self.enabled:
            import rerun as rr

            self._rr = rr
            self._rec = rr.RecordingStream(
                f"calli_{self.application}", recording_id=self.recording_id
            )
            if not self.path.parent.is_dir():
                from calli.errors import InputError

                raise InputError(f"{self.path}: the folder {self.path.parent} does not exist")
            # Record into a side file and rename at the end: no half-written .rrd on failure.
            self._part = self.path.with_name(f".{self.path.name}.part")
            self._rec.save(str(self._part))
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if self._rec is not None:
            self._rec.flush()
            self._rec.disconnect()
            self._rec = None
            if exc_type is None:
                self._part.replace(self.path)
            else:
                self._part.unlink(missing_ok=True)

    def set_step(self, timeline: str, step: int) -> None:
        if self._rec is not None:
            self._rec.set_time(timeline, sequence=int(step))

    def image(self, entity: str, img: np.ndarray) -> None:
        if self._rec is not None:
            self._rec.log(entity, self._rr.Image(np.ascontiguousarray(img)))

    def strips(self, entity: str, strips: list[np.ndarray], radii: float | None = None) -> None:
        if self._rec is not None:
            self._rec.log(
                entity, self._rr.LineStrips2D([np.asarray(s)[:, :2] for s in strips], radii=radii)
            )

    def points(self, entity: str, pts: np.ndarray, radii: float | np.ndarray | None = None) -> None:
        if self._rec is not None:
            self._rec.log(entity, self._rr.Points2D(np.asarray(pts)[:, :2], radii=radii))

    def scalar(self, entity: str, value: float) -> None:
        if self._rec is not None:
            self._rec.log(entity, self._rr.Scalars(float(value)))

    def text(self, entity: str, text: str) -> None:
        if self._rec is not None:
            self._rec.log(entity, self._rr.TextDocument(text), static=True)
