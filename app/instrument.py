"""The instrument's engine: source -> tracker -> gesture recognizer -> notes, in one thread.

:class:`Instrument` owns the playing thread. Each frame of the current source is tracked, the
recognizer turns the fitted hand into notes, and each note is played here (sounddevice), queued
for the water surface, and appended to the note feed the browsers play. The UI reads a
:class:`Snapshot` of the latest frame and steps the water at its own rate; changing the source
is a request the playing thread carries out (OpenGL contexts and the camera stay in it).

Non-realtime sources (recordings, the synthetic hand) are paced at their frame times; when
tracking is slower than that, they play slower rather than skip frames.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from .browser_audio import LoggedNote
from .config import AppConfig
from .gestures import GestureRecognizer, Note, observe
from .recorder import FrameRecorder
from .sources import Source, SourceError
from .water import WaterSurface

log = logging.getLogger("app")

#: builds a tracker for a source: (intrinsics, hand) -> object with update(depth_mm, t=) and .model
TrackerFactory = Callable[[Any, str], Any]


def default_tracker_factory(intrinsics, hand: str):
    """The real tracker (:class:`tracker.pipeline.Tracker`)."""
    from tracker.pipeline import Tracker

    return Tracker(intrinsics, hand=hand)


@dataclass
class Snapshot:
    """What the UI shows of the latest frame."""

    frames: int = 0
    source: str = ""
    status: str = "starting"
    hand_found: bool = False
    pose: Any = None
    model: Any = None
    points: np.ndarray | None = None
    timing_ms: dict = field(default_factory=dict)
    fps: float = 0.0
    t: float = 0.0


class Instrument:
    """The playing instrument.

    Parameters
    ----------
    config : AppConfig
    open_source : callable(spec) -> Source, used for source changes (raises SourceError).
    tracker_factory : builds the tracker for each source.
    local_sound : LocalSound or None.
    record : folder for ``--record`` or None.
    """

    def __init__(self, config: AppConfig, open_source: Callable[[str], Source],
                 tracker_factory: TrackerFactory = default_tracker_factory, local_sound=None,
                 record=None):
        self.config = config
        self._open_source = open_source
        self._factory = tracker_factory
        self.local_sound = local_sound
        self.recorder = FrameRecorder(record) if record else None
        self.sound_on = True
        self.volume = config.sound.volume
        self.sensitivity = config.gestures.sensitivity
        self.water = WaterSurface(config.water)
        self.notes: deque[LoggedNote] = deque(maxlen=config.ui.feed_length)
        self.note_count = 0
        self.listeners: list[Callable[[Note], None]] = []
        self._lock = threading.Lock()
        self._strikes: list[tuple[int, float]] = []
        self._snapshot = Snapshot()
        self._pending: str | Source | None = None
        self._source: Source | None = None
        self._tracker = None
        self._recognizer: GestureRecognizer | None = None
        self._ended = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frame_walls: deque[float] = deque(maxlen=30)
        self._errors = 0
        self._pace: tuple[float, float] | None = None

    # ---- control (any thread)
    def start(self, source: Source) -> None:
        """Start playing ``source`` in the playing thread."""
        self._pending = source
        self._thread = threading.Thread(target=self._run, name="instrument", daemon=True)
        self._thread.start()

    def request_source(self, spec: str) -> None:
        """Switch to the source ``spec`` (``camera``, ``synthetic``, ``demo`` or a path)."""
        self._pending = spec

    def set_sensitivity(self, value: float) -> None:
        self.sensitivity = float(value)
        if self._recognizer is not None:
            self._recognizer.set_sensitivity(value)

    def set_sound(self, on: bool) -> None:
        self.sound_on = bool(on)
        if self.local_sound is not None:
            self.local_sound.muted = not on

    def set_volume(self, volume: float) -> None:
        self.volume = float(np.clip(volume, 0.0, 1.0))
        if self.local_sound is not None:
            self.local_sound.volume = self.volume

    @property
    def threshold_mm(self) -> float:
        return self.config.gestures.threshold_m / max(self.sensitivity, 1e-3) * 1e3

    def snapshot(self) -> Snapshot:
        with self._lock:
            return self._snapshot

    def recent_notes(self) -> list[LoggedNote]:
        with self._lock:
            return list(self.notes)

    def step_water(self, dt: float) -> None:
        """Apply the notes struck since the last call and advance the water by ``dt``."""
        with self._lock:
            strikes, self._strikes = self._strikes, []
        for index, velocity in strikes:
            self.water.strike(index, velocity)
        self.water.step(dt)

    def stop(self, timeout: float = 5.0) -> None:
        """Stop playing; the source and tracker are closed by the playing thread (their OpenGL
        contexts belong to it)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        else:
            self._close_source()
        if self.recorder is not None:
            self.recorder.close()
        if self.local_sound is not None:
            self.local_sound.close()

    # ---- the playing thread
    def _set(self, **kw) -> None:
        with self._lock:
            snap = Snapshot(**{**self._snapshot.__dict__, **kw})
            self._snapshot = snap

    def _close_source(self) -> None:
        for obj in (self._tracker, self._source):
            close = getattr(obj, "close", None)
            if close is not None:
                try:
                    close()
                except Exception as e:  # noqa: BLE001 - closing must not stop the instrument
                    log.debug("closing %s: %s: %s", type(obj).__name__, type(e).__name__, e)
        self._tracker = self._source = None

    def _switch(self) -> None:
        spec, self._pending = self._pending, None
        try:
            source = spec if isinstance(spec, Source) else self._open_source(spec)
        except SourceError as e:
            log.warning("%s", e)
            self._set(status=f"could not open {spec}: {e}" + (" (still playing the previous source)"
                                                                if self._source else ""))
            return
        self._close_source()
        self._source = source
        self._tracker = self._factory(source.intrinsics, source.hand)
        self._recognizer = GestureRecognizer(self.config.gestures, self._tracker.model)
        self._recognizer.set_sensitivity(self.sensitivity)
        self.water.set_hand(source.hand)
        self._ended = False
        self._pace = None
        self._frame_walls.clear()
        log.info("playing %s", source.describe())
        self._set(source=source.describe(), status="playing", hand_found=False, pose=None,
                  points=None, model=self._tracker.model, frames=0)

    def _wait_for(self, t: float) -> None:
        """Pace a non-realtime source: sleep until frame time ``t`` is due."""
        now = time.monotonic()
        if self._pace is None or now - (self._pace[0] + t - self._pace[1]) > 0.5:
            self._pace = (now, t)            # (re)start, or fell behind: play slower
            return
        due = self._pace[0] + t - self._pace[1]
        if due > now:
            self._stop.wait(due - now)

    def _run(self) -> None:
        try:
            self._play()
        finally:
            self._close_source()

    def _play(self) -> None:
        while not self._stop.is_set():
            if self._pending is not None:
                self._switch()
            src = self._source
            if src is None or self._ended:
                self._stop.wait(0.05)
                continue
            try:
                frame = src.read()
            except SourceError as e:
                log.warning("%s", e)
                self._ended = True
                self._set(status=f"stopped: {e}")
                continue
            if frame is None:
                self._ended = True
                log.info("%s ended; choose a source to play again", src.name)
                self._set(status="ended (the recording is over; --loop plays it again)")
                continue
            if not src.realtime:
                self._wait_for(frame.t)
            if src.intrinsics != getattr(self._tracker, "K", src.intrinsics):   # camera resized
                getattr(self._tracker, "close", lambda: None)()
                self._tracker = self._factory(src.intrinsics, src.hand)
            self._process(src, frame)

    def _process(self, src: Source, frame) -> None:
        try:
            state = self._tracker.update(frame.depth_mm, t=frame.t)
        except Exception as e:  # noqa: BLE001 - one bad frame must not stop the instrument
            self._errors += 1
            if self._errors <= 3 or self._errors % 100 == 0:
                log.warning("tracking frame %d failed (%s: %s)", frame.index, type(e).__name__, e)
            return
        if self.recorder is not None:
            try:
                self.recorder.write(src, frame.depth_mm, frame.t)
            except Exception as e:  # noqa: BLE001 - a full disk stops the recording, not the music
                log.warning("recording stopped: %s", e)
                self.recorder = None
        notes = self._recognizer.update(observe(frame.t, state, self.config.gestures.tip_source))
        for note in notes:
            self._emit(note)
        now = time.monotonic()
        self._frame_walls.append(now)
        w = self._frame_walls
        fps = (len(w) - 1) / (w[-1] - w[0]) if len(w) > 1 and w[-1] > w[0] else 0.0
        self._set(frames=self._snapshot.frames + 1, hand_found=bool(state.hand_found),
                  pose=state.pose if state.hand_found else None,
                  points=getattr(state, "points", None), timing_ms=dict(state.timing_ms),
                  fps=fps, t=frame.t, status="playing")

    def _emit(self, note: Note) -> None:
        if self.sound_on and self.local_sound is not None:
            self.local_sound.play(note.index, note.velocity)
        with self._lock:
            self.note_count += 1
            self.notes.append(LoggedNote(self.note_count, note.index, note.velocity,
                                         note.velocity, time.time()))
            self._strikes.append((note.index, note.velocity))
        for fn in list(self.listeners):
            try:
                fn(note)
            except Exception as e:  # noqa: BLE001 - a UI problem must not stop the instrument
                log.debug("note listener failed: %s", e)
