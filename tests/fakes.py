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
