"""``--record DIR``: the frames the tracker sees, written in the recording format while playing.

The folder must be new or empty (checked before the app starts, :func:`check_record_folder`).
Frames are 320 x 240 depth in millimetres with the source's intrinsics and a ``timestamps.csv``;
each is flushed as it is written, so stopping the app loses at most one frame.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

log = logging.getLogger("app")


def check_record_folder(path: str | Path) -> Path:
    """``path`` if a recording may be written there; ValueError (one line) otherwise."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ValueError(f"{p}: exists and is not a folder; --record needs a new or empty folder")
    if p.is_dir() and any(p.iterdir()):
        raise ValueError(f"{p}: folder is not empty; --record never overwrites, choose a new folder")
    if not p.parent.exists():
        raise ValueError(f"{p.parent}: folder does not exist (for --record {p})")
    return p


class FrameRecorder:
    """Writes frames of one source to a recording folder (opened on the first frame)."""

    def __init__(self, path: str | Path):
        self.path = check_record_folder(path)
        self.writer = None
        self.source_name: str | None = None
        self.frames = 0

    def write(self, source, depth_mm: np.ndarray, t: float) -> None:
        """Append a frame of ``source``; frames of any later, different source are not written."""
        from tracker.io import RecordingMeta, RecordingWriter

        if self.writer is None:
            if self.source_name is not None:
                return                      # closed after a change of source
            meta = RecordingMeta(width=source.intrinsics.width, height=source.intrinsics.height,
                                 intrinsics=source.intrinsics, depth_unit_mm=1.0, fps=source.fps,
                                 hand=source.hand, source=source.kind if source.kind != "camera" else "oak-d",
                                 extra={"recorded_from": source.name})
            self.writer = RecordingWriter(self.path, meta)
            self.source_name, self._t0 = source.name, t
            log.info("recording %s to %s", source.name, self.path)
        if source.name != self.source_name:
            self.close()
            log.info("recording stopped (%d frames in %s): the source changed", self.frames, self.path)
            return
        self.writer.write(np.nan_to_num(depth_mm, nan=0.0), t=t - self._t0)
        self.frames += 1

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
