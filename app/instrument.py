"""The instrument's engine: source -> tracker -> gesture recognizer -> notes, in one thread.

:class:`Instrument` owns the playing thread. Each frame of the current source is handed to the
recorder (``--record``), tracked, and :class:`~app.fingers.FingerPlay` turns the fitted hand into
notes, releases and meter levels (and feeds a calibration); each note is played here
(sounddevice), queued for the water surface, and appended to the note feed the browsers play,
and every frame goes to the MIDI and OSC outputs (:class:`~app.outputs.Outputs`). The UI reads a
:class:`Snapshot` of the latest frame and the :class:`~app.messages.MessageLog`, and steps the
water at its own rate; changing the source, recalibrating the tracker's hand shape and
calibrating the fingers are requests the playing thread carries out (OpenGL contexts, the camera
and the trackers stay in it). The hand shape a tracker estimated is the session's: the next
tracker (another source) starts from it.

Nothing fails silently. Opening a source, building its tracker, reading, tracking and
recognizing a frame are each guarded: a failure is a one-line message (page and log) and the
status says so. A failed frame is skipped; ``max_failures_in_a_row`` failures rebuild a failing
tracker once, then give the source up for the next of ``fallback_sources`` that has not failed
since the user last chose one. A source or tracker that cannot be opened keeps the previous
source playing. Should anything else escape, the thread reports it and carries on the same way.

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
from .fingers import FingerPlay
from .gestures import Note
from .messages import MessageLog, one_line
from .outputs import FrameOut, Outputs
from .recorder import Recorder
from .sources import Source
from .water import WaterSurface

log = logging.getLogger("app")

#: builds a tracker for a source: (intrinsics, hand, shape=None) -> object with
#: update(depth_mm, t=) and .model; ``shape`` is the session's hand shape, when one was estimated
TrackerFactory = Callable[..., Any]


def default_tracker_factory(intrinsics, hand: str, shape=None):
    """The real tracker (:class:`tracker.pipeline.Tracker`), calibrating the hand's shape from
    ``shape`` (the session's) or the model's. The sources' frames come through
    :func:`app.sources.fit_depth`, which judged their mixed readings at the camera's size."""
    from tracker.pipeline import Tracker

    return Tracker(intrinsics, hand=hand, shape=shape, mixed_judged=True)


def shape_estimated(tracker) -> bool:
    """Whether ``tracker`` has estimated its hand's shape (its estimator took a step)."""
    return getattr(getattr(tracker, "shape_estimator", None), "steps", 0) > 0


def hand_length_mm(model) -> float:
    """Wrist to middle fingertip of ``model``'s open hand (mm): about 190 mm at scale 1."""
    from tracker.model import JOINT_NAMES, Pose

    joints = model.forward(Pose(palm_center=np.zeros(3))).joints
    return float(np.linalg.norm(joints[JOINT_NAMES.index("middle_tip")] - joints[JOINT_NAMES.index("wrist")]) * 1e3)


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
    dropped: int = 0                # frames the source lost (camera queue)
    fit: Any = None                 # the tracker's fit of the frame (tracker.fit.Fit) or None
    levels: np.ndarray | None = None    # (5,) the meters: each finger's flexion 0..1 (NaN: unknown)
    #: the hand's shape: "model" (not estimated yet), "estimating" or "settled"; its length (mm)
    shape_state: str = "model"
    hand_length_mm: float = 0.0


def _close(obj) -> None:
    close = getattr(obj, "close", None)
    if close is not None:
        try:
            close()
        except Exception as e:  # noqa: BLE001 - closing must not stop the instrument
            log.debug("closing %s: %s", type(obj).__name__, one_line(e))


class Instrument:
    """The playing instrument.

    Parameters
    ----------
    config : AppConfig
    open_source : callable(spec) -> Source, used for source changes (raises SourceError).
    tracker_factory : builds the tracker for each source.
    local_sound : LocalSound or None.
    record : folder for ``--record`` or None.
    outputs : the MIDI and OSC outputs (:class:`~app.outputs.Outputs`), closed by :meth:`stop`.
    """

    def __init__(self, config: AppConfig, open_source: Callable[[str], Source],
                 tracker_factory: TrackerFactory = default_tracker_factory, local_sound=None,
                 record=None, outputs: Outputs | None = None):
        self.config = config
        self._open_source = open_source
        self._factory = tracker_factory
        self.local_sound = local_sound
        self.messages = MessageLog(config.player.messages_kept)
        self.recorder = Recorder(record, config.record, self.messages.report) if record else None
        self.sound_on = True
        self.volume = config.sound.volume
        self.fingers = FingerPlay(config)
        self.outputs = outputs or Outputs()
        self.outputs._report = self.messages.report
        #: the session's hand shape: the last one a tracker estimated (given to the next tracker)
        self.session_shape = None
        self._commands: deque[str] = deque()
        self.flashes = np.full(5, -np.inf)      # time.monotonic() of each finger's last note
        self.water = WaterSurface(config.water)
        self.notes: deque[LoggedNote] = deque(maxlen=config.ui.feed_length)
        self.note_count = 0
        self.listeners: list[Callable[[Note], None]] = []
        self._lock = threading.Lock()
        self._strikes: list[tuple[int, float]] = []
        self._snapshot = Snapshot()
        self._request: tuple[str | Source, bool] | None = None     # (source or spec, by the user)
        self._source: Source | None = None
        self._spec: str | None = None
        self._tracker = None
        self._tracker_K = None
        self._ended = False
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frame_walls: deque[float] = deque(maxlen=30)
        self.errors = 0                 # every failure so far
        self.frames_played = 0          # frames tracked, over every source
        self._failures = 0              # failed frames in a row
        self._rebuilt = False           # the tracker was rebuilt since the last good frame
        self._failed_specs: set[str] = set()
        self._pace: tuple[float, float] | None = None

    # ---- control (any thread)
    def start(self, source: Source) -> None:
        """Start playing ``source`` in the playing thread."""
        self._request = (source, True)
        self._thread = threading.Thread(target=self._run, name="instrument", daemon=True)
        self._thread.start()

    def request_source(self, spec: str) -> None:
        """Switch to the source ``spec`` (``camera``, ``synthetic``, ``demo`` or a path)."""
        with self._lock:
            self._request = (spec, True)

    @property
    def running(self) -> bool:
        """Whether the playing thread is alive."""
        return self._thread is not None and self._thread.is_alive()

    @property
    def sensitivity(self) -> float:
        return self.fingers.sensitivity

    def set_sensitivity(self, value: float) -> None:
        self.fingers.set_sensitivity(value)

    def request(self, command: str) -> None:
        """Ask the playing thread (which owns the tracker) to ``"recalibrate"`` the hand's
        shape, ``"calibrate"`` the fingers or ``"cancel"`` a calibration."""
        if command not in ("recalibrate", "calibrate", "cancel"):
            raise ValueError(f"unknown command {command!r}")
        self._commands.append(command)

    def set_sound(self, on: bool) -> None:
        self.sound_on = bool(on)
        if self.local_sound is not None:
            self.local_sound.muted = not on

    def set_volume(self, volume: float) -> None:
        self.volume = float(np.clip(volume, 0.0, 1.0))
        if self.local_sound is not None:
            self.local_sound.volume = self.volume

    @property
    def threshold_mm(self) -> np.ndarray:
        """(5,) each finger's threshold (mm) at the current sensitivity."""
        return np.asarray(self.fingers.ranges.threshold_m) / max(self.sensitivity, 1e-3) * 1e3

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
        """Stop playing, then finish the recording (every frame queued is written); the source
        and tracker are closed by the playing thread (their OpenGL contexts belong to it)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout)
        else:
            self._close_source()
        if self.recorder is not None:
            self.recorder.close()
        if self.local_sound is not None:
            self.local_sound.close()
        self.outputs.close()

    # ---- the playing thread
    def _set(self, **kw) -> None:
        with self._lock:
            self._snapshot = Snapshot(**{**self._snapshot.__dict__, **kw})

    def _report(self, level: str, text: str, status: str | None = None) -> None:
        self.messages.report(level, text)
        self._set(status=status or text)

    def _drop_tracker(self) -> None:
        self._keep_shape(self._tracker)
        _close(self._tracker)
        self._tracker = self._tracker_K = None
        self.fingers.use_model(None)

    def _keep_shape(self, tracker) -> None:
        """Keep ``tracker``'s hand shape for the session, if it estimated one."""
        if tracker is not None and shape_estimated(tracker):
            self.session_shape = tracker.model.shape

    def _run_commands(self) -> None:
        while self._commands:
            command = self._commands.popleft()
            if command == "recalibrate":
                if self._tracker is not None and hasattr(self._tracker, "recalibrate"):
                    self._tracker.recalibrate()
                    self.messages.report("info", "estimating the hand's size anew")
            elif command == "calibrate":
                self.fingers.start_calibration()
                self.messages.report("info", "calibrating: open the hand, then flex each finger once")
            elif self.fingers.calibrating:
                self.fingers.cancel_calibration()
                self.messages.report("info", self.fingers.last_calibration)

    def _close_source(self) -> None:
        self._drop_tracker()
        _close(self._source)
        self._source = None

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                try:
                    self._step()
                except Exception as e:  # noqa: BLE001 - the last guard: shown, never silent
                    self.errors += 1
                    log.debug("the playing thread failed", exc_info=True)
                    self._give_up(f"the playing thread failed ({one_line(e)})")
        finally:
            self._close_source()

    def _take_request(self):
        with self._lock:
            request, self._request = self._request, None
        return request

    def _step(self) -> None:
        request = self._take_request()
        if request is not None:
            self._switch(*request)
        self._run_commands()
        src = self._source
        if src is None or self._ended:
            self._stop.wait(0.05)
            return
        try:
            frame = src.read()
            arrived = time.perf_counter()
        except Exception as e:  # noqa: BLE001 - SourceError, or a device's own error
            self._frame_failed(f"reading {src.name} failed", e, tracker_fault=False)
            return
        if frame is None:
            self._ended = True
            self._report("info", f"{src.name} ended; choose a source to play again",
                         status="ended (the recording is over; --loop plays it again)")
            return
        if self.recorder is not None:
            self.recorder.add(src, frame)       # before tracking: every frame delivered is kept
        if not src.realtime:
            self._wait_for(frame.t)
            arrived = time.perf_counter()        # the frame is due now
        try:
            if self._tracker is None or src.intrinsics != self._tracker_K:   # a new frame size
                self._drop_tracker()
                self._build_tracker(src)
            state = self._tracker.update(frame.depth_mm, t=frame.t)
        except Exception as e:  # noqa: BLE001 - one bad frame must not stop the instrument
            self._frame_failed(f"tracking frame {frame.index} of {src.name} failed", e)
            return
        try:
            out = self.fingers.update(frame.t, state, arrived)
        except Exception as e:  # noqa: BLE001 - its state may be broken: a fresh one
            self.fingers.use_model(self._tracker.model)
            self._frame_failed(f"recognizing gestures in frame {frame.index} failed", e)
            return
        self._failures, self._rebuilt = 0, False
        for note in out.notes:
            self._emit(note)
        self.outputs.send(out)
        self._show_frame(src, frame, state, out)

    def _show_frame(self, src: Source, frame, state, out: FrameOut) -> None:
        self.frames_played += 1
        now = time.monotonic()
        self._frame_walls.append(now)
        w = self._frame_walls
        fps = (len(w) - 1) / (w[-1] - w[0]) if len(w) > 1 and w[-1] > w[0] else 0.0
        tracker = self._tracker
        self._keep_shape(tracker)
        estimator = getattr(tracker, "shape_estimator", None)
        shape_state = "model" if not shape_estimated(tracker) and self.session_shape is None else \
            "settled" if estimator is not None and estimator.frozen else "estimating"
        model = tracker.model
        length = self._snapshot.hand_length_mm if model is self._snapshot.model and \
            self._snapshot.hand_length_mm else hand_length_mm(model)
        self._set(frames=self._snapshot.frames + 1, hand_found=bool(state.hand_found),
                  pose=state.pose if state.hand_found else None,
                  points=getattr(state, "points", None), timing_ms=dict(state.timing_ms),
                  fps=fps, t=frame.t, status="playing", dropped=src.dropped,
                  fit=getattr(state, "fit", None) if state.hand_found else None,
                  levels=out.levels, model=model, shape_state=shape_state, hand_length_mm=length)

    # ---- failures
    def _frame_failed(self, what: str, e: Exception, tracker_fault: bool = True) -> None:
        """One failed frame: shown; after too many in a row, the tracker or source is replaced."""
        self.errors += 1
        self._failures += 1
        text = f"{what}: {one_line(e)}"
        self._report("warning", text, status=f"error: {text}")
        if self._failures < self.config.player.max_failures_in_a_row:
            self._stop.wait(self.config.player.failure_pause_s)
        elif tracker_fault and not self._rebuilt:
            self._failures, self._rebuilt = 0, True
            self.messages.report("warning", f"{self._failures_text()}: restarting the tracker")
            self._drop_tracker()
            try:
                self._build_tracker(self._source)
            except Exception as e2:  # noqa: BLE001 - cannot even rebuild: give the source up
                self._give_up(f"its tracker cannot be rebuilt ({one_line(e2)})")
        else:
            self._give_up(f"{self._failures_text()} ({text})")

    def _failures_text(self) -> str:
        return f"{self.config.player.max_failures_in_a_row} failed frames in a row"

    def _give_up(self, reason: str) -> None:
        """Close the current source and play the next fallback that has not failed yet."""
        name = self._source.name if self._source is not None else (self._spec or "the source")
        if self._spec is not None:
            self._failed_specs.add(self._spec)
        self._close_source()
        self._failures, self._rebuilt = 0, False
        nxt = next((s for s in self.config.player.fallback_sources if s not in self._failed_specs), None)
        if nxt is None:
            self._ended = True
            self._report("error", f"stopped {name}: {reason}; no other source works, choose one",
                         status=f"stopped: {reason}")
        else:
            self.messages.report("warning", f"gave up {name}: {reason}; playing the {nxt} source instead")
            with self._lock:
                if self._request is None:        # a choice of the user's comes first
                    self._request = (nxt, False)

    def _switch(self, wanted: str | Source, by_user: bool) -> None:
        if by_user:
            self._failed_specs.clear()
        spec = wanted.spec if isinstance(wanted, Source) else wanted
        keep = " (still playing the previous source)" if self._source is not None else ""
        try:
            source = wanted if isinstance(wanted, Source) else self._open_source(wanted)
        except Exception as e:  # noqa: BLE001 - SourceError, or anything a device raises
            self._not_switched(spec, f"could not open {wanted}: {one_line(e)}", keep)
            return
        previous = (self._source, self._tracker, self._tracker_K, self._spec)
        self._keep_shape(self._tracker)          # the new tracker starts from the hand's shape
        self._source, self._spec = source, spec or getattr(source, "spec", None)
        try:
            self._build_tracker(source)
        except Exception as e:  # noqa: BLE001 - e.g. no OpenGL: the previous source plays on
            _close(source)
            self._source, self._tracker, self._tracker_K, self._spec = previous
            self._not_switched(spec, f"could not start tracking {source.name}: {one_line(e)}", keep)
            return
        _close(previous[1])
        _close(previous[0])
        self.water.set_hand(source.hand)
        self._ended, self._pace, self._failures, self._rebuilt = False, None, 0, False
        self._frame_walls.clear()
        self.messages.report("info", f"playing {source.describe()}")
        self._set(source=source.describe(), status="playing", hand_found=False, pose=None,
                  points=None, model=self._tracker.model, frames=0, dropped=0)

    def _not_switched(self, spec: str | None, text: str, keep: str) -> None:
        if keep:
            self._report("warning", text + keep)
            return
        self.errors += 1
        self._spec = spec
        self._give_up(text)

    def _build_tracker(self, source: Source) -> None:
        """A tracker (and recognizer) for ``source``'s frames, given the session's hand shape;
        raises what the factory raises."""
        tracker = self._factory(source.intrinsics, source.hand, shape=self.session_shape)
        self._tracker, self._tracker_K = tracker, source.intrinsics
        self.fingers.use_model(tracker.model)

    def _wait_for(self, t: float) -> None:
        """Pace a non-realtime source: sleep until frame time ``t`` is due."""
        now = time.monotonic()
        if self._pace is None or now - (self._pace[0] + t - self._pace[1]) > 0.5:
            self._pace = (now, t)            # (re)start, or fell behind: play slower
            return
        due = self._pace[0] + t - self._pace[1]
        if due > now:
            self._stop.wait(due - now)

    def _emit(self, note: Note) -> None:
        if self.sound_on and self.local_sound is not None:
            try:
                self.local_sound.play(note.index, note.velocity)
            except Exception as e:  # noqa: BLE001 - the page still plays it
                self.messages.report("warning", f"playing a note on this machine failed: {one_line(e)}")
        with self._lock:
            self.note_count += 1
            self.notes.append(LoggedNote(self.note_count, note.index, note.velocity,
                                         note.velocity, time.time()))
            self._strikes.append((note.index, note.velocity))
            self.flashes[note.index] = time.monotonic()
        for fn in list(self.listeners):
            try:
                fn(note)
            except Exception as e:  # noqa: BLE001 - a UI problem must not stop the instrument
                log.debug("note listener failed: %s", e)
