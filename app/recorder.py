"""``--record DIR``: every frame the sources deliver, as they delivered it, written by a thread.

The playing thread hands each delivered frame (:class:`~app.sources.RawFrame`: the camera's own
resolution and depth unit) to :meth:`Recorder.add` *before* tracking it, so a frame the tracker
fails on is still recorded. ``add`` never blocks: frames wait in a bounded queue for the writer
thread, and a frame that finds the queue full is dropped and counted, as are the frames the
camera's own queue dropped (gaps in its sequence numbers). Nothing is lost unseen.

The recording format is the project's (docs/conventions.md), plus these ``meta.json`` keys:

- ``recorded_from``: the source's name;
- ``dropped_frames``: how many frames the source gave (or lost) that are not in the recording;
- ``drops``: where they are missing, ``[{"before_frame": i, "count": n, "cause": "camera" |
  "writer"}, ...]``: ``n`` frames belong just before frame ``i``;
- ``complete``: true once the recording was closed cleanly (``meta.json`` is rewritten about once
  a second while recording, and at the end);
- ``stopped_by``: the error that stopped it early (a full disk), if any.

Each source, and each frame size of a source, gets its own folder: ``DIR`` for the first,
then ``DIR-2``, ``DIR-3``, ... (the first name that is new or empty). Nothing is overwritten.
A write error (a full disk) stops the recording with a message, and the frames written so far
stay a readable recording: a frame half written is removed.
"""

from __future__ import annotations

import json
import logging
import os
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from tracker.io import RecordingError, RecordingMeta, RecordingWriter

from .config import RecordConfig
from .sources import RawFrame

log = logging.getLogger("app")

#: report(level, one-line text): how the recorder tells the page and the log
Report = Callable[[str, str], None]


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


@dataclass
class Drop:
    """``count`` frames missing just before frame ``before_frame`` of a part."""

    before_frame: int
    count: int
    cause: str          # "camera": its queue overflowed; "writer": the writer fell behind


@dataclass
class Part:
    """One folder of the recording: the frames of one source at one size."""

    path: Path
    source: str
    key: tuple
    meta: RecordingMeta
    writer: RecordingWriter | None
    t0: float
    frames: int = 0
    drops: list[Drop] = field(default_factory=list)

    @property
    def dropped(self) -> int:
        return sum(d.count for d in self.drops)


@dataclass(frozen=True)
class RecordStatus:
    """What the recorder has done so far."""

    parts: tuple[tuple[Path, int, int], ...]    # (folder, frames written, frames dropped)
    delivered: int          # frames the sources gave or lost while recording
    written: int
    dropped: int            # counted in the parts' meta.json
    not_written: int        # delivered after a write error stopped the recording
    error: str | None

    def text(self) -> str:
        """One line for the page and the log."""
        where = ", ".join(str(p) for p, _, _ in self.parts) or "(nothing yet)"
        line = f"recorded {self.written} frames to {where}, {self.dropped} dropped"
        if self.error:
            line += f"; stopped: {self.error} ({self.not_written} later frames not written)"
        return line


@dataclass
class _Item:
    source: str
    kind: str
    fps: float
    hand: str
    raw: RawFrame
    lost_before: int            # frames the full queue dropped just before this one


@dataclass
class _Stop:
    lost_before: int


class Recorder:
    """Writes the frames of ``add`` to ``path`` (and ``path-2``, ... after a change of source).

    Parameters
    ----------
    path : a new or empty folder (checked here).
    config : RecordConfig
    report : called with (level, one-line text) for what the user must see; logging by default.
    """

    def __init__(self, path: str | Path, config: RecordConfig = RecordConfig(), report: Report | None = None):
        self.path = check_record_folder(path)
        self.config = config
        self._report = report or (lambda level, text: log.log(logging.getLevelName(level.upper()), text))
        self._queue: queue.Queue = queue.Queue(maxsize=config.queue_frames)
        self._lock = threading.Lock()
        self._parts: list[Part] = []
        self._part: Part | None = None
        self._lost = 0                  # producer side: dropped since the last queued frame
        self._delivered = 0
        self._not_written = [0, 0]      # counted by [the playing thread, the writer thread]
        self._error: str | None = None
        self._meta_at = 0.0
        self._closed = False
        self._thread = threading.Thread(target=self._loop, name="recorder", daemon=True)
        self._thread.start()

    # ---- the playing thread
    def add(self, source, frame) -> None:
        """Queue every frame ``source`` delivered with ``frame`` (never blocks)."""
        if self._closed:
            return
        for raw in frame.delivered:
            self._delivered += 1 + raw.dropped_before
            if self._error is not None:
                self._not_written[0] += 1 + raw.dropped_before
                continue
            item = _Item(source.name, source.kind, source.fps, source.hand, raw, self._lost)
            try:
                self._queue.put_nowait(item)
                self._lost = 0
            except queue.Full:
                self._lost += 1 + raw.dropped_before

    def status(self) -> RecordStatus:
        with self._lock:
            parts = tuple((p.path, p.frames, p.dropped) for p in self._parts)
        return RecordStatus(parts, self._delivered, sum(f for _, f, _ in parts),
                            sum(d for _, _, d in parts), sum(self._not_written), self._error)

    def close(self) -> RecordStatus:
        """Write what is queued, finish the folders (``complete``), stop the writer thread."""
        if not self._closed:
            self._closed = True
            try:
                self._queue.put(_Stop(self._lost), timeout=self.config.close_timeout_s)
                self._thread.join(self.config.close_timeout_s)
            except queue.Full:
                pass
            if self._thread.is_alive():
                self._report("error", f"the recording in {self.path} could not be finished within "
                                      f"{self.config.close_timeout_s:g} s (the disk is too slow?)")
        return self.status()

    # ---- the writer thread
    def _loop(self) -> None:
        while True:
            item = self._queue.get()
            if isinstance(item, _Stop):
                if item.lost_before and self._part is not None:
                    self._part.drops.append(Drop(self._part.frames, item.lost_before, "writer"))
                break
            if self._error is not None:
                self._not_written[1] += 1 + item.raw.dropped_before + item.lost_before
                continue
            try:
                self._write(item)
            except Exception as e:  # noqa: BLE001 - a full disk, or anything else: never silent
                self._failed(e)
        if self._part is not None and self._error is None:
            try:
                self._finish(self._part)
            except (OSError, RecordingError) as e:
                self._failed(e)
        status = self.status()
        if status.parts:
            self._report("info", status.text())

    def _write(self, item: _Item) -> None:
        part = self._part_for(item)
        raw = item.raw
        if item.lost_before:
            part.drops.append(Drop(part.frames, item.lost_before, "writer"))
        if raw.dropped_before:
            part.drops.append(Drop(part.frames, raw.dropped_before, "camera"))
        part.writer.write(raw.data, t=raw.t - part.t0, raw=raw.data.dtype.kind in "ui")
        part.frames += 1
        now = time.monotonic()
        if now - self._meta_at > self.config.meta_every_s:
            self._write_meta(part)
            self._meta_at = now

    def _part_for(self, item: _Item) -> Part:
        raw = item.raw
        key = (item.source, raw.data.shape, raw.intrinsics, raw.unit_mm)
        if self._part is not None and self._part.key == key:
            return self._part
        previous = self._part
        if previous is not None:
            self._finish(previous)
        path = self.path if not self._parts else self._next_free()
        h, w = raw.data.shape
        meta = RecordingMeta(width=w, height=h, intrinsics=raw.intrinsics, depth_unit_mm=raw.unit_mm,
                             fps=item.fps, hand=item.hand if item.hand in ("right", "left") else "unknown",
                             source="oak-d" if item.kind == "camera" else item.kind,
                             extra={"recorded_from": item.source})
        part = Part(path, item.source, key, meta, RecordingWriter(path, meta), raw.t)
        with self._lock:
            self._parts.append(part)
            self._part = part
        self._write_meta(part)
        if previous is None:
            self._report("info", f"--record: writing {item.source} to {path}")
        else:
            why = "the source changed" if previous.source != item.source else "the frame size changed"
            self._report("info", f"{why}: writing {item.source} to {path} ({previous.frames} frames "
                                 f"kept in {previous.path})")
        return part

    def _next_free(self) -> Path:
        k = len(self._parts) + 1
        while True:
            p = self.path.with_name(f"{self.path.name}-{k}")
            if not p.exists() or (p.is_dir() and not any(p.iterdir())):
                return p
            k += 1

    def _finish(self, part: Part) -> None:
        part.writer.close()
        self._write_meta(part, complete=True)

    def _write_meta(self, part: Part, complete: bool = False, stopped_by: str | None = None) -> None:
        """meta.json with the drop count, replaced atomically (a failed write keeps the last)."""
        extra = {**part.meta.extra, "dropped_frames": part.dropped, "complete": complete,
                 "drops": [d.__dict__ for d in part.drops]}
        if stopped_by:
            extra["stopped_by"] = stopped_by
        meta = RecordingMeta(part.meta.width, part.meta.height, part.meta.intrinsics,
                             part.meta.depth_unit_mm, part.meta.fps, part.meta.hand, part.meta.source, extra)
        path, tmp = part.path / "meta.json", part.path / ".meta.json.tmp"
        try:
            with open(tmp, "w", encoding="utf-8") as f:
                f.write(json.dumps(meta.to_json(), indent=1) + "\n")
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        except OSError:
            tmp.unlink(missing_ok=True)
            raise

    def _failed(self, e: Exception) -> None:
        """A write error: stop recording, keep what was written readable, tell the user."""
        part = self._part
        if isinstance(e, OSError):
            reason = f"{e.filename}: {e.strerror}" if e.filename and e.strerror else f"{e.strerror or e}"
        else:
            reason = str(e)
        self._error = " ".join(reason.split())
        if part is None:
            self._report("error", f"recording stopped: {self._error}; nothing was written")
            return
        kept = _repair(part)
        with self._lock:
            part.frames = kept
        try:
            self._write_meta(part, stopped_by=self._error)
        except OSError:
            pass                        # the last meta.json written stays, and it is valid
        self._report("error", f"recording stopped: {self._error}; the {kept} frames written to "
                              f"{part.path} are kept and readable")


def _repair(part: Part) -> int:
    """After a failed write, make ``part`` a valid recording again; the frames it keeps.

    A frame is complete when its PNG and its timestamps.csv row are both there; a row or PNG
    of a frame half written is removed, and so is the writer's temporary file.
    """
    try:
        part.writer.close()
    except OSError:
        pass                            # flushing on a full disk fails again; the file is closed
    rows = 0
    ts = part.path / "timestamps.csv"
    if ts.exists():
        data = ts.read_bytes()
        keep = 0
        lines = data.split(b"\n")
        if lines and lines[0] == b"frame,t":
            keep = len(lines[0]) + 1
            for line in lines[1:-1]:              # the last piece has no newline: incomplete
                k, _, t = line.partition(b",")
                try:
                    ok = int(k) == rows and float(t) == float(t)
                except ValueError:
                    ok = False
                if not ok:
                    break
                rows += 1
                keep += len(line) + 1
        with open(ts, "r+b") as f:
            f.truncate(keep)
    depth = part.path / "depth"
    for p in depth.iterdir() if depth.is_dir() else ():
        if p.name.startswith(".") or not p.name[:6].isdigit() or int(p.name[:6]) >= rows:
            p.unlink()
    return rows
