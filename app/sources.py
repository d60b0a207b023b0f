"""Depth sources of the instrument: an OAK-D camera, a recording, or a synthetic hand.

Every source delivers :class:`DepthFrame` objects at the tracker's resolution (320 x 240 by
default) with matching :class:`~tracker.camera.Intrinsics`, and ``None`` once it has ended. Each
frame also carries what the source delivered as it was (:class:`RawFrame`: its own resolution
and depth unit), which is what ``--record`` writes.

- :class:`app.camera.CameraSource`: a Luxonis OAK-D through depthai (v3 API), in its own module.
- :class:`app.realsense.RealSenseSource`: an Intel RealSense (D400, SR300/SR305) through
  pyrealsense2, in its own module.
- :class:`RecordingSource`: a recording folder (docs/conventions.md), looping or stopping at its end.
- :class:`SyntheticSource`: a virtual hand playing a melody (:func:`app.performance.melody`),
  rendered with Kinect-class noise, so the demo works on any machine.

:func:`open_source` picks one from the command line's ``--source`` (an OAK-D if attached, else a
RealSense, else the bundled demo recording, else the synthetic hand). Errors are
:class:`SourceError`, one line.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from tracker.camera import Intrinsics
from tracker.clean import drop_mixed_readings, reduce_depth
from tracker.model import Pose

from .config import SourceConfig

log = logging.getLogger("app")
ROOT = Path(__file__).resolve().parents[1]
DEMO_RECORDING = ROOT / "assets" / "demo"


class SourceError(Exception):
    """A source cannot be opened or read; ``str()`` is one line for the user."""


@dataclass
class RawFrame:
    """A frame as its source delivered it, before cropping and scaling: what ``--record`` writes."""

    #: (H, W) uint16 with data * unit_mm = depth in mm, or float mm (unit_mm 1) from a source
    #: that renders, quantized only when written; 0 = no reading
    data: np.ndarray
    unit_mm: float
    intrinsics: Intrinsics      # of ``data``
    t: float                    # on the source's clock (s)
    #: frames the source produced but lost just before this one (a camera queue overflowing)
    dropped_before: int = 0


@dataclass
class DepthFrame:
    """One depth frame to track: (H, W) float32 mm (0 = no reading), time on the source's clock (s).

    ``delivered`` holds every frame the source gave with this one, oldest first, this frame's own
    last: a camera hands over the frames that queued up while the last one was tracked; only the
    newest is tracked, all are recorded.
    """

    depth_mm: np.ndarray
    t: float
    index: int
    truth: Pose | None = None      # the synthetic hand's true pose
    delivered: list[RawFrame] = field(default_factory=list)


class Source:
    """Base of the sources: ``name``, ``intrinsics``, ``hand``, ``fps``; ``read()`` and ``close()``.

    ``realtime`` sources (the camera) deliver frames on their own clock and the player takes the
    newest; the others are paced by the player at their frame times.
    """

    kind = "source"
    realtime = False

    def __init__(self, name: str, intrinsics: Intrinsics, hand: str, fps: float):
        self.name, self.intrinsics, self.hand, self.fps = name, intrinsics, hand, fps
        #: what open_source was given for it ("camera", "demo", "synthetic" or a path): the
        #: player uses it to fall back to another source, never the same one
        self.spec: str | None = None
        #: frames the source lost so far (a camera queue overflowing)
        self.dropped = 0

    def read(self) -> DepthFrame | None:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def describe(self) -> str:
        return self.name


def fit_depth(depth: np.ndarray, K: Intrinsics, width: int, height: int) -> tuple[np.ndarray, Intrinsics]:
    """Centre-crop ``depth`` to the aspect of ``width`` x ``height`` and resize it: binned as
    the tracker bins a wide frame (:func:`tracker.clean.reduce_depth`) when the size is a whole
    multiple of it (a 640 x 480 camera), else nearest-neighbour, after dropping the mixed
    readings at the camera's resolution (:func:`tracker.clean.drop_mixed_readings`; the
    app's tracker is told, ``Tracker(mixed_judged=True)``).

    Returns the new depth image and its intrinsics (principal point moved by the crop, focal
    lengths scaled, pixel centres kept aligned as :meth:`Intrinsics.scaled` does).
    """
    h, w = depth.shape
    target = width / height
    if abs(w / h - target) > 1e-6:
        if w / h > target:
            cw, ch = int(round(h * target)), h
        else:
            cw, ch = w, int(round(w / target))
        x0, y0 = (w - cw) // 2, (h - ch) // 2
        depth = depth[y0:y0 + ch, x0:x0 + cw]
        K = Intrinsics(K.fx, K.fy, K.cx - x0, K.cy - y0, cw, ch)
    if depth.shape != (height, width):
        step = depth.shape[0] // height
        if step > 1 and depth.shape == (height * step, width * step):
            depth = reduce_depth(depth, step, K.fx)
        else:
            depth = cv2.resize(drop_mixed_readings(depth, K.fx), (width, height), interpolation=cv2.INTER_NEAREST)
        K = K.scaled(width, height)
    else:
        depth = drop_mixed_readings(depth, K.fx)
    return np.ascontiguousarray(depth, dtype=np.float32), K


# --------------------------------------------------------------------------- cameras

class LiveSource(Source):
    """Base of the cameras (:mod:`app.camera`, :mod:`app.realsense`): frames on the camera's own
    clock, numbered by it (a gap is frames it lost, counted), handed over all at once (the newest
    tracked, all recorded), and the device released by ``on_close``.

    Parameters
    ----------
    name, intrinsics, hand, fps : as :class:`Source` (``intrinsics``: the tracked frames').
    config : SourceConfig
    on_close : releases the device, or None.
    """

    realtime = True

    def __init__(self, name: str, intrinsics: Intrinsics, hand: str, fps: float, config: SourceConfig,
                 on_close=None):
        super().__init__(name, intrinsics, hand, fps)
        self.config, self._on_close = config, on_close
        self._t0: float | None = None
        self._last: int | None = None
        self._i = 0

    def _stamp(self, number: int, t: float) -> tuple[float, int]:
        """A frame's time from the first frame (s) and how many frames were lost just before it,
        from its number (``t`` on the camera's clock, s). A number that goes back is a restarted
        device: nothing lost."""
        dropped = max(0, number - self._last - 1) if self._last is not None else 0
        self._last = number
        self.dropped += dropped
        self._t0 = t if self._t0 is None else self._t0
        return t - self._t0, dropped

    def _deliver(self, delivered: list[RawFrame]) -> DepthFrame:
        """The frame to track (the newest, cropped and scaled) with every frame delivered."""
        newest = delivered[-1]
        depth, K = fit_depth(newest.data * np.float32(newest.unit_mm), newest.intrinsics,
                             self.config.width, self.config.height)
        self.intrinsics = K
        frame = DepthFrame(depth, newest.t, self._i, delivered=delivered)
        self._i += 1
        return frame

    def close(self) -> None:
        if self._on_close is None:
            return
        try:
            self._on_close()
        except Exception as e:  # noqa: BLE001 - closing must not raise
            log.debug("closing %s: %s", self.name, e)
        self._on_close = None


# --------------------------------------------------------------------------- recordings

class RecordingSource(Source):
    """Frames of a recording folder, at its own frame times; loops or ends (``read() -> None``)."""

    kind = "recording"

    def __init__(self, path: str | os.PathLike, loop: bool = True, config: SourceConfig = SourceConfig(),
                 hand: str | None = None):
        from tracker.io import RecordingError, RecordingReader

        path = Path(path)
        if path.is_dir() and not (path / "meta.json").exists():
            raise SourceError(f"{path}: not a recording (no meta.json; a recording is a folder "
                              "with meta.json and depth/, see docs/conventions.md)")
        try:
            self.reader = RecordingReader(path)
            if len(self.reader) == 0:
                raise SourceError(f"{path}: the recording has no frames")
            self._t = self.reader.timestamps
        except RecordingError as e:
            raise SourceError(str(e)) from None
        meta = self.reader.meta
        side = hand or (meta.hand if meta.hand in ("right", "left") else "right")
        _, K = fit_depth(np.zeros((meta.height, meta.width), np.float32), meta.intrinsics,
                         config.width, config.height)
        super().__init__(f"recording {path}", K, side, meta.fps)
        self.path, self.loop, self.config = path, loop, config
        self._i, self._lap = 0, 0
        self.period = float(self._t[-1] - self._t[0]) + 1.0 / meta.fps
        self.ended = False

    def read(self) -> DepthFrame | None:
        from tracker.io import RecordingError

        if self._i >= len(self.reader):
            if not self.loop:
                self.ended = True
                return None
            self._i, self._lap = 0, self._lap + 1
        i = self._i
        self._i += 1
        try:
            stored = self.reader.depth_raw(i)
        except RecordingError as e:
            raise SourceError(str(e)) from None
        meta = self.reader.meta
        depth, _ = fit_depth(stored * np.float32(meta.depth_unit_mm), meta.intrinsics,
                             self.config.width, self.config.height)
        t = float(self._t[i] - self._t[0]) + self._lap * self.period
        return DepthFrame(depth, t, i, delivered=[RawFrame(stored, meta.depth_unit_mm, meta.intrinsics, t)])

    def describe(self) -> str:
        return f"{self.name} ({len(self.reader)} frames, {'looping' if self.loop else 'once'})"


# --------------------------------------------------------------------------- synthetic hand

class SyntheticSource(Source):
    """A virtual hand playing a looping melody, rendered to depth with Kinect-class noise.

    Each :meth:`read` advances virtual time by ``1 / fps``: if tracking is slower than real time
    the tune plays slower, but the tracker sees every frame. The renderer is created on the
    first read, in the thread that reads (OpenGL contexts belong to a thread).
    """

    kind = "synthetic"

    def __init__(self, performance=None, hand: str = "right", config: SourceConfig = SourceConfig(),
                 noise: bool = True, seed: int = 0):
        from .performance import melody

        K = Intrinsics.kinect_qvga()
        if (K.width, K.height) != (config.width, config.height):
            K = K.scaled(config.width, config.height)
        super().__init__("synthetic hand", K, hand, config.synthetic_fps)
        self.performance = performance or melody()
        self.noise, self._rng = noise, np.random.default_rng(seed)
        self._renderer = None
        self._i = 0

    def read(self) -> DepthFrame:
        from tracker.model import HandModel, HandShape
        from tracker.render import Renderer
        from tracker.synth import BACKGROUND_MM, KinectNoise

        if self._renderer is None:
            self._renderer = Renderer(self.intrinsics, HandModel(HandShape(hand=self.hand)),
                                      background_mm=BACKGROUND_MM)
            self._noise = KinectNoise()
        t = self._i / self.fps
        pose = self.performance.pose_at(t % self.performance.duration)
        depth = self._renderer.render(pose, with_points=False).depth_mm
        if self.noise:
            depth = self._noise.apply(depth, self._rng)
        # recorded at 1 mm, the recording format's default unit (the writer rounds it); a copy,
        # as the writer thread reads it while the tracker has the frame
        frame = DepthFrame(depth, t, self._i, truth=pose,
                           delivered=[RawFrame(depth.copy(), 1.0, self.intrinsics, t)])
        self._i += 1
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def describe(self) -> str:
        return f"synthetic hand playing '{self.performance.name}' ({self.performance.duration:.0f} s loop)"


# --------------------------------------------------------------------------- choosing one

#: sources that, named on the command line but not attached, fall back to the demo (one line)
FALLS_BACK = ("realsense",)


def open_source(spec: str | None, loop: bool = True, hand: str | None = None,
                config: SourceConfig = SourceConfig(), fall_back: bool = False) -> Source:
    """The source named by ``--source``: ``camera``, ``realsense``, ``synthetic``, ``demo`` or a
    recording path.

    ``None`` (the default) is an OAK-D camera if one is attached, else a RealSense, else the
    bundled demo recording (``assets/demo``), else the synthetic hand; each fallback is logged.
    With ``fall_back`` (the command line's), a ``realsense`` that is not there is one warning
    line, then the demo recording plays.
    """
    if spec is not None:
        try:
            source = _open(spec, loop, hand, config)
        except SourceError as e:
            if not (fall_back and spec in FALLS_BACK):
                raise
            log.warning("%s; playing the demo recording", e)
            return open_source("demo", loop, hand, config, fall_back=False) if DEMO_RECORDING.exists() \
                else open_source("synthetic", loop, hand, config)
        source.spec = spec
        return source
    why = []
    for camera in ("camera", "realsense"):
        try:
            return open_source(camera, loop, hand, config)
        except SourceError as e:
            why.append(str(e))
    log.info("%s; playing the demo recording", "; ".join(why))
    try:
        return open_source("demo", loop, hand, config)
    except SourceError as e:
        log.warning("%s; playing the synthetic hand", e)
    return open_source("synthetic", loop, hand, config)


def _open(spec: str, loop: bool, hand: str | None, config: SourceConfig) -> Source:
    if spec == "camera":
        from .camera import CameraSource

        return CameraSource.open(config, hand or "right")
    if spec == "realsense":
        from .realsense import RealSenseSource

        return RealSenseSource.open(config, hand or "right")
    if spec == "synthetic":
        return SyntheticSource(hand=hand or "right", config=config)
    if spec == "demo":
        return RecordingSource(DEMO_RECORDING, loop, config, hand)
    return RecordingSource(spec, loop, config, hand)
