"""Depth sources of the instrument: an OAK-D camera, a recording, or a synthetic hand.

Every source delivers :class:`DepthFrame` objects at the tracker's resolution (320 x 240 by
default) with matching :class:`~tracker.camera.Intrinsics`, and ``None`` once it has ended.

- :class:`CameraSource`: a Luxonis OAK-D through depthai (v3 API). Depth is aligned to the
  colour camera, centre-cropped to 4:3 and scaled, with the factory calibration's intrinsics.
  The device search is bounded (:func:`find_cameras`), so a machine without a camera never hangs.
- :class:`RecordingSource`: a recording folder (DESIGN.md format), looping or stopping at its end.
- :class:`SyntheticSource`: a virtual hand playing a melody (:func:`app.performance.melody`),
  rendered with Kinect-class noise, so the demo works on any machine.

:func:`open_source` picks one from the command line's ``--source`` (camera if attached, else the
bundled demo recording, else the synthetic hand). Errors are :class:`SourceError`, one line.
"""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path
import cv2
import numpy as np

from tracker.camera import Intrinsics
from tracker.model import Pose

from .bounded import bounded
from .config import SourceConfig

log = logging.getLogger("app")
ROOT = Path(__file__).resolve().parents[1]
DEMO_RECORDING = ROOT / "assets" / "demo"


class SourceError(Exception):
    """A source cannot be opened or read; ``str()`` is one line for the user."""


@dataclass
class DepthFrame:
    """One depth frame: (H, W) float32 mm (0 = no reading), time on the source's clock (s)."""

    depth_mm: np.ndarray
    t: float
    index: int
    truth: Pose | None = None      # the synthetic hand's true pose


class Source:
    """Base of the sources: ``name``, ``intrinsics``, ``hand``, ``fps``; ``read()`` and ``close()``.

    ``realtime`` sources (the camera) deliver frames on their own clock and the player takes the
    newest; the others are paced by the player at their frame times.
    """

    kind = "source"
    realtime = False

    def __init__(self, name: str, intrinsics: Intrinsics, hand: str, fps: float):
        self.name, self.intrinsics, self.hand, self.fps = name, intrinsics, hand, fps

    def read(self) -> DepthFrame | None:
        raise NotImplementedError

    def close(self) -> None:
        pass

    def describe(self) -> str:
        return self.name


def fit_depth(depth: np.ndarray, K: Intrinsics, width: int, height: int) -> tuple[np.ndarray, Intrinsics]:
    """Centre-crop ``depth`` to the aspect of ``width`` x ``height`` and resize it (nearest).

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
        depth = cv2.resize(depth, (width, height), interpolation=cv2.INTER_NEAREST)
        K = K.scaled(width, height)
    return np.ascontiguousarray(depth, dtype=np.float32), K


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
                              "with meta.json and depth/, see DESIGN.md)")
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
            raw = self.reader.depth_mm(i)
        except RecordingError as e:
            raise SourceError(str(e)) from None
        depth, _ = fit_depth(raw, self.reader.meta.intrinsics, self.config.width, self.config.height)
        t = float(self._t[i] - self._t[0]) + self._lap * self.period
        return DepthFrame(depth, t, i)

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
        frame = DepthFrame(depth, t, self._i, truth=pose)
        self._i += 1
        return frame

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def describe(self) -> str:
        return f"synthetic hand playing '{self.performance.name}' ({self.performance.duration:.0f} s loop)"


# --------------------------------------------------------------------------- OAK-D camera

def search_cameras(timeout: float = 3.0) -> tuple[list, str]:
    """depthai DeviceInfo of every attached OAK device, found within ``timeout`` seconds, and
    why there is none when the list is empty (depthai missing, the search failed or timed out)."""
    os.environ.setdefault("DEPTHAI_LEVEL", "error")   # no USB-protocol warnings at import

    def search():
        import depthai as dai

        return list(dai.Device.getAllAvailableDevices())

    try:
        devices = bounded(search, timeout, "the device search", SourceError)
    except SourceError as e:
        return [], str(e)
    return devices, "" if devices else "no device attached"


def find_cameras(timeout: float = 3.0) -> list:
    """The attached OAK devices (:func:`search_cameras` without the reason)."""
    return search_cameras(timeout)[0]


class CameraSource(Source):
    """Depth from a Luxonis OAK-D (depthai v3), aligned to its colour camera (CAM_A).

    Use :meth:`open`, which searches for a device first (bounded) and raises SourceError when
    there is none.
    """

    kind = "camera"
    realtime = True

    def __init__(self, device_info, config: SourceConfig = SourceConfig(), hand: str = "right"):
        import depthai as dai

        self.config = config
        w, h = config.camera_size

        def start():
            device = dai.Device(device_info)
            pipeline = dai.Pipeline(device)
            left = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_B)
            right = pipeline.create(dai.node.Camera).build(dai.CameraBoardSocket.CAM_C)
            stereo = pipeline.create(dai.node.StereoDepth)
            stereo.setDefaultProfilePreset(dai.node.StereoDepth.PresetMode.DEFAULT)
            stereo.setLeftRightCheck(True)
            stereo.setSubpixel(True)
            stereo.setDepthAlign(dai.CameraBoardSocket.CAM_A)
            stereo.setOutputSize(w, h)
            left.requestOutput((w, h), fps=config.camera_fps).link(stereo.left)
            right.requestOutput((w, h), fps=config.camera_fps).link(stereo.right)
            queue = stereo.depth.createOutputQueue(maxSize=2, blocking=False)
            pipeline.start()
            return device, pipeline, queue

        self._device, self._pipeline, self._queue = bounded(
            start, config.camera_connect_s, "starting the OAK-D depth pipeline", SourceError)
        self._calib = self._device.readCalibration()
        self._dai = dai
        self._K_raw: Intrinsics | None = None
        self._t0: float | None = None
        self._i = 0
        name = getattr(device_info, "deviceId", None) or getattr(device_info, "name", "OAK-D")
        K0 = self._intrinsics_for(w, h)
        _, K = fit_depth(np.zeros((h, w), np.float32), K0, config.width, config.height)
        super().__init__(f"OAK-D camera {name}", K, hand, config.camera_fps)

    @classmethod
    def open(cls, config: SourceConfig = SourceConfig(), hand: str = "right") -> "CameraSource":
        devices, why = search_cameras(config.camera_search_s)
        if not devices:
            raise SourceError(f"no OAK-D camera found ({why})")
        return cls(devices[0], config, hand)

    def _intrinsics_for(self, w: int, h: int) -> Intrinsics:
        M = np.asarray(self._calib.getCameraIntrinsics(self._dai.CameraBoardSocket.CAM_A, w, h))
        return Intrinsics(float(M[0, 0]), float(M[1, 1]), float(M[0, 2]), float(M[1, 2]), w, h)

    def read(self) -> DepthFrame | None:
        from datetime import timedelta

        msg = self._queue.get(timedelta(seconds=2.0))
        if msg is None:
            raise SourceError("the OAK-D camera sent no frame for 2 s (unplugged?)")
        raw = np.asarray(msg.getFrame(), dtype=np.float32)      # uint16 mm
        h, w = raw.shape
        if self._K_raw is None or (self._K_raw.width, self._K_raw.height) != (w, h):
            self._K_raw = self._intrinsics_for(w, h)
        depth, K = fit_depth(raw, self._K_raw, self.config.width, self.config.height)
        self.intrinsics = K
        ts = msg.getTimestamp().total_seconds()
        self._t0 = ts if self._t0 is None else self._t0
        frame = DepthFrame(depth, ts - self._t0, self._i)
        self._i += 1
        return frame

    def close(self) -> None:
        try:
            self._pipeline.stop()
            self._device.close()
        except Exception as e:  # noqa: BLE001 - closing must not raise
            log.debug("closing the camera: %s", e)


# --------------------------------------------------------------------------- choosing one

def open_source(spec: str | None, loop: bool = True, hand: str | None = None,
                config: SourceConfig = SourceConfig()) -> Source:
    """The source named by ``--source``: ``camera``, ``synthetic``, ``demo`` or a recording path.

    ``None`` (the default) is the camera if one is attached, else the bundled demo recording
    (``assets/demo``), else the synthetic hand; each fallback is logged.
    """
    if spec == "camera":
        return CameraSource.open(config, hand or "right")
    if spec == "synthetic":
        return SyntheticSource(hand=hand or "right", config=config)
    if spec == "demo":
        return RecordingSource(DEMO_RECORDING, loop, config, hand)
    if spec is not None:
        return RecordingSource(spec, loop, config, hand)
    try:
        return CameraSource.open(config, hand or "right")
    except SourceError as e:
        log.info("%s; playing the demo recording", e)
    try:
        return RecordingSource(DEMO_RECORDING, loop, config, hand)
    except SourceError as e:
        log.warning("%s; playing the synthetic hand", e)
    return SyntheticSource(hand=hand or "right", config=config)
