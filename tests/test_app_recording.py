"""``--record``: every frame the source delivers, at its own resolution, written by a thread;
every frame missing is counted in meta.json; a full disk is a message and a readable recording."""

import errno
import json
import signal
import time

import numpy as np
import pytest

from app.camera import CameraSource
from app.config import AppConfig, RecordConfig
from app.instrument import Instrument
from app.process import AppProcess
from app.recorder import Recorder, check_record_folder
from app.serve import free_port
from app.sources import DepthFrame, RawFrame, RecordingSource, SourceError
from tracker.io import RecordingReader

from .fakes import (K, FakeQueue, FakeTracker, camera_frames, distinct_frame, distinct_recording,
                    frame_sources, oak_intrinsics, wait_for)


class Src:
    """What the recorder needs of a source."""

    def __init__(self, name="OAK-D camera x", kind="camera", fps=30.0, hand="right"):
        self.name, self.kind, self.fps, self.hand = name, kind, fps, hand


def raw_frame(i, K=K, dropped=0, t0=5.0):
    return DepthFrame(np.zeros((1, 1), np.float32), t0 + i / 30, i,
                      delivered=[RawFrame(distinct_frame(i, K.width, K.height), 1.0, K, t0 + i / 30, dropped)])


def play(instrument, source, timeout=30):
    """Play ``source`` (a recording played once) to its end, then stop the instrument."""
    instrument.start(source)
    assert wait_for(lambda: instrument.snapshot().status.startswith(("ended", "stopped")), timeout)
    instrument.stop()


def test_record_folder_never_overwrites(tmp_path):
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "mine.txt").write_text("mine")
    with pytest.raises(ValueError, match="not empty"):
        check_record_folder(tmp_path / "full")
    with pytest.raises(ValueError, match="does not exist"):
        check_record_folder(tmp_path / "no" / "such")
    r = Recorder(tmp_path / "take")
    for i in range(3):
        r.add(Src(), raw_frame(i))
    status = r.close()
    assert status.written == 3 and status.dropped == 0 and status.delivered == 3
    rec = RecordingReader(tmp_path / "take")
    assert len(rec) == 3 and rec.meta.source == "oak-d"
    assert rec.timestamps[0] == 0.0 and np.array_equal(rec.depth_raw(2), distinct_frame(2, K.width, K.height))
    assert rec.meta.extra["complete"] is True and rec.meta.extra["dropped_frames"] == 0
    assert (tmp_path / "full" / "mine.txt").read_text() == "mine"


def test_a_frame_whose_tracking_fails_is_still_recorded(tmp_path):
    src_path = distinct_recording(tmp_path / "src", n=6, K=K, unit_mm=1.0)

    class FailsOnFrame2(FakeTracker):
        def update(self, depth, t=None):
            if self.frames == 2:
                self.frames += 1
                raise RuntimeError("no hand model fits")
            return super().update(depth, t)

    inst = Instrument(AppConfig(), lambda spec: None, tracker_factory=FailsOnFrame2,
                      record=tmp_path / "take")
    play(inst, RecordingSource(src_path, loop=False))
    rec = RecordingReader(tmp_path / "take")
    assert len(rec) == 6
    assert all(np.array_equal(rec.depth_raw(i), distinct_frame(i, K.width, K.height)) for i in range(6))


def test_the_sources_own_frames_are_recorded_at_their_resolution_and_unit(tmp_path):
    src_path = distinct_recording(tmp_path / "src", n=5)            # 640 x 480, 0.125 mm
    inst = Instrument(AppConfig(), lambda spec: None, tracker_factory=FakeTracker, record=tmp_path / "take")
    play(inst, RecordingSource(src_path, loop=False))
    src, rec = RecordingReader(src_path), RecordingReader(tmp_path / "take")
    assert (rec.meta.width, rec.meta.height, rec.meta.depth_unit_mm) == (640, 480, 0.125)
    assert rec.intrinsics == src.intrinsics and len(rec) == 5
    assert all(np.array_equal(rec.depth_raw(i), src.depth_raw(i)) for i in range(5))
    assert np.allclose(rec.timestamps, src.timestamps)


def test_the_synthetic_hand_is_recorded_at_1_mm(tmp_path):
    from app.sources import SyntheticSource

    inst = Instrument(AppConfig(), lambda spec: None, tracker_factory=FakeTracker, record=tmp_path / "take")
    inst.start(SyntheticSource(noise=False))
    assert wait_for(lambda: inst.snapshot().frames >= 3, 30)
    inst.stop()
    rec = RecordingReader(tmp_path / "take")
    assert len(rec) >= 3 and (rec.meta.width, rec.meta.depth_unit_mm, rec.meta.source) == (320, 1.0, "synthetic")
    again = SyntheticSource(noise=False)                 # the same first frame, rendered again
    try:
        first = again.read().depth_mm
    finally:
        again.close()
    assert np.array_equal(rec.depth_raw(0), np.round(first).astype(np.uint16)) and (first > 0).mean() > 0.05


def test_camera_frames_are_all_recorded_and_its_drops_counted(tmp_path):
    seqs = [0, 1, 2, 5, 6, 10]                       # the device queue lost 3, 4 and 7, 8, 9
    cam = CameraSource(FakeQueue(camera_frames(seqs)), oak_intrinsics, "OAK-D camera FAKE")

    def opener(spec):
        raise SourceError("no such source")

    inst = Instrument(AppConfig(), opener, tracker_factory=FakeTracker, record=tmp_path / "take")
    play(inst, cam)
    rec = RecordingReader(tmp_path / "take")
    assert (rec.meta.width, rec.meta.height) == (640, 400) and rec.intrinsics == oak_intrinsics(640, 400)
    assert [int(rec.depth_raw(i)[0, 0]) - 600 for i in range(len(rec))] == seqs
    assert np.allclose(rec.timestamps, (np.array(seqs) - seqs[0]) / 30)
    meta = rec.meta.extra
    assert meta["dropped_frames"] == 5 and meta["complete"] is True
    assert meta["drops"] == [{"before_frame": 3, "count": 2, "cause": "camera"},
                             {"before_frame": 5, "count": 3, "cause": "camera"}]
    assert "recorded 6 frames to" in inst.recorder.status().text() and "5 dropped" in inst.recorder.status().text()
    assert any("5 dropped" in m.text for m in inst.messages.recent())


def test_a_writer_that_falls_behind_drops_and_counts(tmp_path, monkeypatch):
    from tracker.io import RecordingWriter

    real = RecordingWriter.write

    def slow(self, *a, **kw):
        time.sleep(0.03)
        return real(self, *a, **kw)

    monkeypatch.setattr(RecordingWriter, "write", slow)
    r = Recorder(tmp_path / "take", RecordConfig(queue_frames=2))
    for i in range(40):
        r.add(Src(), raw_frame(i))
        time.sleep(0.005)
    status = r.close()
    rec = RecordingReader(tmp_path / "take")
    assert status.written == len(rec) and status.delivered == 40
    assert 0 < status.dropped == rec.meta.extra["dropped_frames"] and len(rec) + status.dropped == 40
    # each frame kept is where the drops say it is
    index, expect = 0, []
    drops = {d["before_frame"]: d["count"] for d in rec.meta.extra["drops"]}
    for k in range(len(rec)):
        index += drops.get(k, 0)
        expect.append(index)
        index += 1
    assert [int(rec.depth_raw(k)[0, 0]) - 4000 for k in range(len(rec))] == [37 * i for i in expect]
    assert {d["cause"] for d in rec.meta.extra["drops"]} == {"writer"}


def test_a_change_of_source_records_into_a_new_folder(tmp_path):
    a = distinct_recording(tmp_path / "a", n=4, K=K, unit_mm=1.0)
    b = distinct_recording(tmp_path / "b", n=3)
    (tmp_path / "take-2").mkdir()
    (tmp_path / "take-2" / "mine.txt").write_text("mine")        # taken: never written into
    inst = Instrument(AppConfig(), lambda spec: RecordingSource(spec, loop=False),
                      tracker_factory=FakeTracker, record=tmp_path / "take")
    inst.start(RecordingSource(a, loop=False))
    assert wait_for(lambda: inst.snapshot().status.startswith("ended"))
    inst.request_source(str(b))
    assert wait_for(lambda: inst.snapshot().frames == 3 and inst.snapshot().status.startswith("ended"))
    inst.stop()
    first, second = RecordingReader(tmp_path / "take"), RecordingReader(tmp_path / "take-3")
    assert len(first) == 4 and (first.meta.width, first.meta.extra["complete"]) == (320, True)
    assert len(second) == 3 and (second.meta.width, second.meta.depth_unit_mm) == (640, 0.125)
    assert second.meta.extra["recorded_from"].startswith(f"recording {b}")
    assert (tmp_path / "take-2" / "mine.txt").read_text() == "mine"
    assert any(m.text.startswith(f"the source changed: writing recording {b}") and "take-3" in m.text
               and "4 frames kept in" in m.text for m in inst.messages.recent())


class Disk:
    """Files opened through ``open`` share ``budget`` bytes; the write that overflows it writes
    what fits and fails with ENOSPC, as on a full disk."""

    def __init__(self, budget: float = float("inf")):
        self.budget, self.writes = budget, []

    def open(self, path, mode="r", *a, **kw):
        import builtins

        f = builtins.open(path, mode, *a, **kw)
        return self._File(f, self, str(path)) if any(c in mode for c in "wa+") else f

    class _File:
        def __init__(self, f, disk, path):
            self._f, self._disk, self._path = f, disk, path

        def write(self, data):
            n = len(data.encode() if isinstance(data, str) else data)
            self._disk.writes.append((self._path, n))
            if n > self._disk.budget:
                fits = int(self._disk.budget)
                self._f.write(data[:fits])
                self._f.flush()
                self._disk.budget = 0
                raise OSError(errno.ENOSPC, "No space left on device", self._path)
            self._disk.budget -= n
            return self._f.write(data)

        def __getattr__(self, name):
            return getattr(self._f, name)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            self._f.close()


def _record(tmp_path, monkeypatch, disk, n=12):
    import app.recorder
    import tracker.io

    monkeypatch.setattr(tracker.io, "open", disk.open, raising=False)
    monkeypatch.setattr(app.recorder, "open", disk.open, raising=False)
    messages = []
    r = Recorder(tmp_path / "take", RecordConfig(meta_every_s=0.0),
                 report=lambda level, text: messages.append((level, text)))
    for i in range(n):
        r.add(Src(), raw_frame(i))
        time.sleep(0.01)
    return r.close(), messages


@pytest.mark.parametrize("where", ["a frame's PNG", "a frame's timestamp"])
def test_a_full_disk_is_a_message_and_the_recording_so_far_stays_readable(tmp_path, monkeypatch, where):
    probe = Disk()
    (tmp_path / "probe").mkdir()
    _record(tmp_path / "probe", monkeypatch, probe)        # where every byte goes, disk not full
    writes = probe.writes
    nth = [i for i, (p, _) in enumerate(writes) if ("depth" in p if "PNG" in where else "timestamps" in p)]
    target = nth[6 if "PNG" in where else 7]               # frame 6's (timestamps.csv: after its header)
    budget = sum(n for _, n in writes[:target]) + writes[target][1] // 2
    status, messages = _record(tmp_path, monkeypatch, Disk(budget))
    rec = RecordingReader(tmp_path / "take")
    assert len(rec) == status.written == 6
    assert all(np.array_equal(rec.depth_raw(i), distinct_frame(i, K.width, K.height)) for i in range(6))
    assert not [p for p in (tmp_path / "take" / "depth").iterdir() if p.name.startswith(".")]
    assert status.error and "No space left on device" in status.error and status.not_written >= 5
    level, text = messages[-2]
    assert level == "error" and "No space left on device" in text
    assert text.endswith(f"the 6 frames written to {tmp_path / 'take'} are kept and readable")
    assert "stopped: " in status.text()


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_record_through_the_cli_and_interrupt_it(tmp_path, sig):
    n = 30
    src = distinct_recording(tmp_path / "src", n=n)               # 640 x 480, 0.125 mm, 30 fps
    take = tmp_path / "take"
    with AppProcess(["--source", src, "--record", take, "--port", free_port(), "--no-local-sound"],
                    tmp_path / "app.log") as app:
        app.url()
        assert wait_for(lambda: len(list((take / "depth").glob("*.png"))) >= 45 if take.exists() else False, 60)
        assert app.stop(sig) == 0, app.log()
    log = app.log()
    assert "Traceback" not in log
    rec = RecordingReader(take)
    meta = rec.meta.extra
    assert meta["complete"] is True and (rec.meta.width, rec.meta.height, rec.meta.depth_unit_mm) == (640, 480, 0.125)
    summary = [line for line in log.splitlines() if line.startswith("app: recorded ")]
    assert summary == [f"app: recorded {len(rec)} frames to {take}, {meta['dropped_frames']} dropped"], log
    # frame for frame: each recorded frame is the source's next one, after the drops counted
    drops = {d["before_frame"]: d["count"] for d in meta["drops"]}
    expect, index = [], 0
    for k in range(len(rec)):
        index += drops.get(k, 0)
        expect.append(index % n)
        index += 1
    assert frame_sources(rec, n) == expect
    assert all(np.array_equal(rec.depth_raw(k), distinct_frame(expect[k], 640, 480)) for k in (0, len(rec) - 1))
    t = rec.timestamps
    assert t[0] == 0 and np.all(np.diff(t) > 0)
    assert json.loads((take / "meta.json").read_text())["dropped_frames"] == meta["dropped_frames"]
