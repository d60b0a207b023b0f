"""Stand-ins for the app's tests: recordings, a tracker, a depthai camera queue, waiting."""

import time
from datetime import timedelta
from types import SimpleNamespace

import numpy as np

from app.sources import Source
from tracker.camera import Intrinsics
from tracker.io import RecordingMeta, RecordingWriter
from tracker.model import FINGERS, HandModel

K = Intrinsics.kinect_qvga()


def write_recording(path, n=5, K=K):
    meta = RecordingMeta(width=K.width, height=K.height, intrinsics=K, fps=30.0, hand="right",
                         source="synthetic")
    with RecordingWriter(path, meta) as w:
        for i in range(n):
            w.write(np.full((K.height, K.width), 800.0 + i, np.float32), t=i / 30)
    return path


class FakeTracker:
    """Hand states from the synthetic source's own performance (no depth processing)."""

    def __init__(self, K, hand, perf=None, shape=None):
        self.K, self.model, self.perf, self.frames = K, HandModel(shape) if shape else HandModel(), perf, 0
        self.shape_given = shape

    def update(self, depth, t=None):
        self.frames += 1
        if self.perf is None:
            return SimpleNamespace(hand_found=False, pose=None, fingertips={}, model_fingertips={},
                                   points=None, timing_ms={"total": 1.0})
        pose = self.perf.pose_at(t % self.perf.duration)
        tips = self.model.forward(pose).fingertips
        d = {f: tips[i] for i, f in enumerate(FINGERS)}
        return SimpleNamespace(hand_found=True, pose=pose, fingertips=d, model_fingertips=d,
                               points=tips, timing_ms={"detect": 1.0, "total": 2.0})


def wait_for(cond, timeout=20.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if cond():
            return True
        time.sleep(0.02)
    return False


class FakeDepthMsg:
    """A depthai ImgFrame of depth: uint16 mm, a sequence number, a host timestamp."""

    def __init__(self, depth: np.ndarray, seq: int, t: float):
        self.depth, self.seq, self.t = depth, seq, t

    def getFrame(self):
        return self.depth

    def getSequenceNum(self):
        return self.seq

    def getTimestamp(self):
        return timedelta(seconds=self.t)


class FakeQueue:
    """A depthai MessageQueue: ``get(timeout)`` gives the oldest message or None once empty,
    ``tryGetAll()`` all that wait (with ``live``, none: a camera delivering one frame per read);
    ``fail`` (an exception) is raised by every get once the messages are used up."""

    def __init__(self, messages=(), live: bool = False, fail: Exception | None = None):
        self.messages, self.live, self.fail = list(messages), live, fail

    def get(self, timeout: timedelta):
        if not self.messages and self.fail is not None:
            raise self.fail
        return self.messages.pop(0) if self.messages else None

    def tryGetAll(self):
        if self.live:
            return []
        out, self.messages = self.messages, []
        return out


def oak_intrinsics(w: int, h: int) -> Intrinsics:
    """An OAK-D's colour-aligned depth intrinsics at w x h (fx of about 0.8 w)."""
    return Intrinsics(0.8 * w, 0.8 * w, (w - 1) / 2, (h - 1) / 2, w, h)


def camera_frames(seqs, w=640, h=400, fps=30.0):
    """Depth messages with the given sequence numbers, each frame distinct (value 600 + seq)."""
    return [FakeDepthMsg(np.full((h, w), 600 + s, np.uint16), s, 100.0 + s / fps) for s in seqs]


class FlakySource(Source):
    """Wraps a source; its reads numbered in ``fail_on`` (1-based) raise ``error`` instead."""

    def __init__(self, inner: Source, fail_on, error: Exception = RuntimeError("X_LINK_ERROR: device lost")):
        super().__init__(inner.name, inner.intrinsics, inner.hand, inner.fps)
        self.kind, self.realtime, self.spec = inner.kind, inner.realtime, getattr(inner, "spec", None)
        self.inner, self.fail_on, self.error, self.reads = inner, set(fail_on), error, 0

    def read(self):
        self.reads += 1
        if self.reads in self.fail_on:
            raise self.error
        return self.inner.read()

    def close(self):
        self.inner.close()


def distinct_recording(path, n=30, K=Intrinsics(476.0, 476.0, 319.5, 239.5, 640, 480), unit_mm=0.125,
                       fps=30.0):
    """A recording whose every frame differs (stored values 4000 + u + v + 37 i), at the size
    and depth unit of an SR305 by default."""
    meta = RecordingMeta(width=K.width, height=K.height, intrinsics=K, depth_unit_mm=unit_mm, fps=fps,
                         hand="right", source="sr305-like")
    with RecordingWriter(path, meta) as w:
        for i in range(n):
            w.write(distinct_frame(i, K.width, K.height), t=i / fps, raw=True)
    return path


def distinct_frame(i: int, w: int, h: int) -> np.ndarray:
    v, u = np.mgrid[0:h, 0:w]
    return (4000 + u + v + 37 * i).astype(np.uint16)


def frame_sources(rec, n_source: int) -> list[int]:
    """For a recording of a looping ``distinct_recording`` of ``n_source`` frames: the source
    frame each recorded frame is, found from its values."""
    out = []
    for k in range(len(rec)):
        d = rec.depth_raw(k)
        out.append(int(round((int(d[0, 0]) - 4000) / 37)) % n_source)
    return out


# --------------------------------------------------------------------------- pyrealsense2

class FakeRSFrame:
    """A pyrealsense2 depth frame: its buffer (reused by the camera), number and time (ms)."""

    def __init__(self, data: np.ndarray, number: int, t_ms: float):
        self.data, self.number, self.t_ms = data, number, t_ms

    def __bool__(self):
        return True

    def get_data(self):
        return self.data

    def get_frame_number(self):
        return self.number

    def get_timestamp(self):
        return self.t_ms


class FakeRSFrameset:
    """A pyrealsense2 frameset; an empty one is falsy (what ``poll_for_frames`` gives)."""

    def __init__(self, depth: FakeRSFrame | None = None):
        self.depth = depth

    def __bool__(self):
        return self.depth is not None

    def get_depth_frame(self):
        return self.depth


class FakeRealSense:
    """Stands in for the pyrealsense2 module: one camera (or none) and its pipeline.

    ``offered``: the depth stream sizes the camera gives; ``unit_m``: its depth scale;
    ``fx``: its focal length at ``offered[0]``; framesets are queued with :meth:`queue`;
    ``fail`` is raised by ``wait_for_frames`` once they are used up (default: the timeout).
    """

    camera_info = SimpleNamespace(name="name", serial_number="serial", product_line="product_line")
    stream = SimpleNamespace(depth="depth")
    format = SimpleNamespace(z16="z16")

    def __init__(self, name="Intel RealSense SR305", serial="0123", line="SR300", offered=((640, 480),),
                 unit_m=0.000125, fx=476.0, attached=True):
        self.info = {"name": name, "serial": serial, "product_line": line}
        self.offered, self.unit_m, self.fx, self.attached = list(offered), unit_m, fx, attached
        self.framesets: list[FakeRSFrameset] = []
        self.started, self.stopped, self.requests = None, False, []
        self.fail: Exception | None = None
        fake = self

        class Device:
            def supports(self, key):
                return True

            def get_info(self, key):
                return fake.info[key]

        class Config:
            def __init__(self):
                self.serial, self.size = None, None

            def enable_device(self, serial):
                self.serial = serial

            def enable_stream(self, stream, *args):
                self.size = tuple(args[:2]) if len(args) >= 3 else None     # (w, h, format, fps)
                fake.requests.append(args)

        self._Device, self.config = Device, Config
        self.context = lambda: SimpleNamespace(query_devices=lambda: [Device()] if fake.attached else [])
        self.pipeline = lambda: fake

    def start(self, cfg):
        size = cfg.size or self.offered[0]
        if size not in self.offered:
            raise RuntimeError("Couldn't resolve requests")
        self.started = (cfg.serial, size)
        w, h = size
        k = w / self.offered[0][0]
        intr = SimpleNamespace(fx=self.fx * k, fy=self.fx * k, ppx=(w - 1) / 2 + 3.5, ppy=(h - 1) / 2 - 2.0,
                               width=w, height=h)
        sensor = SimpleNamespace(get_depth_scale=lambda: self.unit_m)
        return SimpleNamespace(
            get_device=lambda: SimpleNamespace(first_depth_sensor=lambda: sensor),
            get_stream=lambda s: SimpleNamespace(as_video_stream_profile=lambda: SimpleNamespace(
                get_intrinsics=lambda: intr)))

    def queue(self, numbers, fps=30.0):
        """Queue depth frames with these frame numbers, each distinct (value 4000 + number)."""
        w, h = self.started[1] if self.started else self.offered[0]
        for n in numbers:
            self.framesets.append(FakeRSFrameset(FakeRSFrame(np.full((h, w), 4000 + n, np.uint16), n,
                                                             1000.0 * (50.0 + n / fps))))

    def wait_for_frames(self, timeout_ms=5000):
        if self.framesets:
            return self.framesets.pop(0)
        raise self.fail or RuntimeError(f"Frame didn't arrive within {timeout_ms}")

    def poll_for_frames(self):
        return self.framesets.pop(0) if self.framesets else FakeRSFrameset()

    def stop(self):
        self.stopped = True


def plate_with_mixed_ring(size, box, near=600.0, far=1000.0, mixed=800.0, seed=0):
    """A depth frame (rows, columns ``size``) of a wall at ``far`` mm with a plate at ``near``
    over ``box`` (v0, v1, u0, u1), whose outermost ring of pixels reads ``mixed`` +- 3 mm: mixed
    readings that agree with each other. Returns the frame and the ring's mask."""
    v0, v1, u0, u1 = box
    d = np.full(size, far, np.float32)
    d[v0:v1, u0:u1] = near
    ring = np.zeros(d.shape, bool)
    ring[v0 - 1:v1 + 1, u0 - 1:u1 + 1] = True
    ring[v0:v1, u0:u1] = False
    d[ring] = mixed + np.random.default_rng(seed).uniform(-3.0, 3.0, ring.sum())
    return d, ring
