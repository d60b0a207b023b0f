"""The playing thread never fails silently: failures injected at every stage are shown (a message
and the status) and the instrument recovers, or plays another source."""

import threading
import time

import pytest

from app.camera import CameraSource
from app.config import AppConfig, PlayerConfig, SourceConfig
from app.instrument import Instrument
from app.sources import RecordingSource, SourceError, SyntheticSource

from .fakes import FakeQueue, FakeTracker, FlakySource, camera_frames, oak_intrinsics, wait_for, write_recording

X_LINK = RuntimeError("Couldn't read data from stream: 'depth' (X_LINK_ERROR)")


def fake_factory(built=None, fail=None):
    """A tracker factory; ``fail(n)`` (n = 1, 2, ...) returns an exception to raise, or None."""
    built = [] if built is None else built

    def factory(K, hand, shape=None):
        if fail is not None and (e := fail(len(built) + 1)) is not None:
            built.append(None)
            raise e
        built.append(FakeTracker(K, hand))
        return built[-1]

    return factory


@pytest.fixture
def make():
    """Instrument(...), stopped after the test (no thread of one test runs into the next)."""
    made = []

    def make(*args, **kw):
        made.append(Instrument(*args, **kw))
        return made[-1]

    yield make
    for inst in made:
        inst.stop()


def warnings(inst):
    return [m.line() for m in inst.messages.recent() if m.level != "info"]


@pytest.fixture
def demo(tmp_path):
    """An opener whose "demo" is a small looping recording of its own, and what it opened."""
    rec = write_recording(tmp_path / "demo", n=5)
    opened = []

    def opener(spec):
        opened.append(spec)
        if spec != "demo":
            raise SourceError(f"no such source {spec}")
        src = RecordingSource(rec, loop=True)
        src.spec = "demo"
        return src

    opener.opened = opened
    opener.name = f"recording {rec}"
    return opener


def test_a_source_failing_once_is_shown_and_the_playing_goes_on(tmp_path, make):
    src = FlakySource(RecordingSource(write_recording(tmp_path / "r", n=5), loop=True), fail_on={4})
    inst = make(AppConfig(), lambda spec: None, tracker_factory=fake_factory())
    inst.start(src)
    assert wait_for(lambda: inst.snapshot().frames >= 8), inst.snapshot()
    assert inst.running and inst.snapshot().status == "playing" and inst.errors == 1
    assert warnings(inst) == [f"reading {src.name} failed: RuntimeError: X_LINK_ERROR: device lost"]
    inst.stop()


def test_a_source_that_keeps_failing_is_replaced_by_a_working_one(tmp_path, demo, make):
    src = FlakySource(RecordingSource(write_recording(tmp_path / "r", n=5), loop=True),
                      fail_on=range(4, 10**6))
    inst = make(AppConfig(), demo, tracker_factory=fake_factory())
    inst.start(src)
    assert wait_for(lambda: inst.snapshot().source.startswith(demo.name) and inst.snapshot().frames >= 3)
    assert inst.running and demo.opened == ["demo"] and inst.errors == 5
    gave_up = warnings(inst)[-1]
    assert gave_up.startswith(f"gave up {src.name}: 5 failed frames in a row (reading {src.name} failed: "
                              "RuntimeError: X_LINK_ERROR")
    assert gave_up.endswith("playing the demo source instead")
    inst.stop()


def test_a_tracker_that_cannot_be_built_at_start_falls_back(tmp_path, demo, make):
    src = RecordingSource(write_recording(tmp_path / "r", n=5), loop=True)
    factory = fake_factory(fail=lambda n: RuntimeError("EGL: no display") if n == 1 else None)
    inst = make(AppConfig(), demo, tracker_factory=factory)
    inst.start(src)
    assert wait_for(lambda: inst.snapshot().source.startswith(demo.name) and inst.snapshot().frames >= 3)
    assert inst.running
    assert f"could not start tracking {src.name}: RuntimeError: EGL: no display" in warnings(inst)[-1]


def test_a_tracker_that_cannot_be_built_for_a_new_source_keeps_the_old(tmp_path, make):
    rec = write_recording(tmp_path / "r", n=5)
    factory = fake_factory(fail=lambda n: RuntimeError("EGL: no display") if n == 2 else None)
    inst = make(AppConfig(), lambda spec: RecordingSource(spec), tracker_factory=factory)
    inst.start(RecordingSource(rec, loop=True))
    assert wait_for(lambda: inst.snapshot().frames >= 3)
    inst.request_source(str(rec))
    assert wait_for(lambda: "still playing the previous source" in " ".join(warnings(inst)))
    frames = inst.snapshot().frames
    assert wait_for(lambda: inst.snapshot().frames > frames + 2) and inst.running
    inst.stop()


def test_when_nothing_works_the_page_says_stopped_and_a_new_choice_plays(tmp_path, demo, make):
    src = RecordingSource(write_recording(tmp_path / "r", n=5), loop=True)
    broken = [True]
    factory = fake_factory(fail=lambda n: RuntimeError("EGL: no display") if broken[0] else None)
    inst = make(AppConfig(), demo, tracker_factory=factory)
    inst.start(src)
    assert wait_for(lambda: inst.snapshot().status.startswith("stopped:"))
    assert inst.running and demo.opened == ["demo", "synthetic"]      # every fallback tried
    assert warnings(inst)[-1].endswith("no other source works, choose one")
    broken[0] = False
    inst.request_source("demo")                              # the user chooses again
    assert wait_for(lambda: inst.snapshot().status == "playing" and inst.snapshot().frames >= 2)
    inst.stop()


def test_a_recognizer_failure_is_shown_and_a_fresh_one_takes_over(tmp_path, monkeypatch, make):
    from app import gestures

    calls = [0]
    real = gestures.GestureRecognizer.update

    def update(self, obs):
        calls[0] += 1
        if calls[0] == 3:
            raise ValueError("array must not contain infs or NaNs")
        return real(self, obs)

    monkeypatch.setattr(gestures.GestureRecognizer, "update", update)
    inst = make(AppConfig(), lambda spec: None, tracker_factory=fake_factory())
    inst.start(RecordingSource(write_recording(tmp_path / "r", n=5), loop=True))
    assert wait_for(lambda: inst.snapshot().frames >= 6)
    assert inst.running and inst.errors == 1
    assert warnings(inst) == ["recognizing gestures in frame 2 failed: ValueError: array must not "
                              "contain infs or NaNs"]
    inst.stop()


def test_a_failing_tracker_is_shown_then_rebuilt(tmp_path, make):
    built = []

    class Broken(FakeTracker):
        def update(self, depth, t=None):
            raise FloatingPointError("overflow in the CCD")

    def factory(K, hand, shape=None):
        built.append(Broken(K, hand) if not built else FakeTracker(K, hand))
        return built[-1]

    inst = make(AppConfig(), lambda spec: None, tracker_factory=factory)
    inst.start(RecordingSource(write_recording(tmp_path / "r", n=5), loop=True))
    assert wait_for(lambda: inst.snapshot().frames >= 3)
    assert inst.running and len(built) == 2 and inst.errors == 5
    said = warnings(inst)
    assert said[:5] == [f"tracking frame {i} of recording {tmp_path / 'r'} failed: FloatingPointError: "
                        "overflow in the CCD" for i in range(5)]
    assert said[5:] == ["5 failed frames in a row: restarting the tracker"]
    inst.stop()


def test_a_synthetic_hand_that_cannot_render_falls_back(monkeypatch, demo, make):
    from tracker.render import Renderer

    def render(self, *a, **kw):
        raise RuntimeError("eglMakeCurrent failed")

    monkeypatch.setattr(Renderer, "render", render)
    src = SyntheticSource()
    src.spec = "synthetic"
    inst = make(AppConfig(), demo, tracker_factory=fake_factory())
    inst.start(src)
    assert wait_for(lambda: inst.snapshot().source.startswith(demo.name) and inst.snapshot().frames >= 2)
    assert "reading synthetic hand failed: RuntimeError: eglMakeCurrent failed" in warnings(inst)[0]
    inst.stop()


def test_an_unplugged_camera_is_shown_and_replaced(demo, make):
    queue = FakeQueue(camera_frames(range(6)), live=True, fail=X_LINK)
    cam = CameraSource(queue, oak_intrinsics, "OAK-D camera FAKE")
    cam.spec = "camera"
    inst = make(AppConfig(), demo, tracker_factory=fake_factory())
    inst.start(cam)
    assert wait_for(lambda: inst.snapshot().source.startswith(demo.name) and inst.snapshot().frames >= 2)
    said = warnings(inst)
    assert said[0] == ("reading OAK-D camera FAKE failed: the OAK-D camera stopped (Couldn't read data "
                       "from stream: 'depth' (X_LINK_ERROR)) (x5)")
    assert said[1].startswith("gave up OAK-D camera FAKE: 5 failed frames in a row")
    inst.stop()


def test_anything_else_that_escapes_is_shown_and_the_thread_carries_on(tmp_path, demo, make):
    inst = make(AppConfig(), demo, tracker_factory=fake_factory())
    real = inst._show_frame
    calls = [0]

    def show(*a):
        calls[0] += 1
        if calls[0] == 2:
            raise KeyError("pose")
        real(*a)

    inst._show_frame = show
    src = RecordingSource(write_recording(tmp_path / "r", n=5), loop=True)
    inst.start(src)
    assert wait_for(lambda: inst.snapshot().source.startswith(demo.name) and inst.snapshot().frames >= 2)
    assert inst.running
    assert warnings(inst)[0].startswith(f"gave up {src.name}: the playing thread failed (KeyError: 'pose')")
    inst.stop()


def test_failures_show_on_the_page(tmp_path, make):
    import viser

    from app.sound import sound_paths
    from app.ui import InstrumentUI, md_escape

    from app.serve import free_port

    src = FlakySource(RecordingSource(write_recording(tmp_path / "r", n=5), loop=True),
                      fail_on=range(3, 10**6))
    config = AppConfig(player=PlayerConfig(max_failures_in_a_row=10**6, failure_pause_s=0.01))
    inst = make(config, lambda spec: None, tracker_factory=fake_factory())
    server = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    try:
        inst.start(src)
        assert wait_for(lambda: inst.snapshot().model is not None)
        ui = InstrumentUI(server, inst, config, {"r": str(tmp_path / "r")}, "r", sound_paths())
        assert wait_for(lambda: inst.errors >= 3)
        ui.update(0.05)
        why = md_escape(f"reading {src.name} failed: RuntimeError: X_LINK_ERROR: device lost")
        assert f"error: {why}" in ui.status.content
        assert why in ui.messages.content and "(x" in ui.messages.content
        inst.stop()
        ui.update(0.05)                  # the thread is gone: the page says so
        assert "stopped: the playing thread is not running" in ui.status.content
    finally:
        inst.stop()
        server.stop()


def test_a_source_wider_than_the_tracker_builds_it_once(tmp_path, make):
    from app.instrument import default_tracker_factory
    from tracker.camera import Intrinsics

    big = Intrinsics(570.0, 570.0, 319.5, 239.5, 640, 480)
    rec = write_recording(tmp_path / "big", n=4, K=big)
    built = []

    def factory(K, hand, shape=None):
        built.append(default_tracker_factory(K, hand))
        return built[-1]

    inst = make(AppConfig(), lambda spec: None, tracker_factory=factory)
    inst.start(RecordingSource(rec, loop=True, config=SourceConfig(width=640, height=480)))
    assert wait_for(lambda: inst.snapshot().frames >= 6, timeout=60)
    inst.stop()
    assert len(built) == 1 and built[0].K.width == 320          # tracked at half its size


class SlowToTake(Instrument):
    """Reading the pending request takes 0.2 s in the playing thread: a thread switch right
    after that read, which is rare but possible, is made certain."""

    @property
    def _request(self):
        value = self.__dict__.get("_slow_request")
        if value is not None and threading.current_thread().name == "instrument":
            time.sleep(0.2)
        return value

    @_request.setter
    def _request(self, value):
        self.__dict__["_slow_request"] = value


@pytest.mark.parametrize("delay", [0.1, 0.3, 0.45])
def test_no_request_to_change_source_is_lost(tmp_path, delay):
    recs = {name: write_recording(tmp_path / name, n=3) for name in ("a", "b")}
    inst = SlowToTake(AppConfig(), lambda spec: RecordingSource(recs[spec], loop=True),
                      tracker_factory=fake_factory())
    try:
        inst.start(RecordingSource(recs["a"], loop=True))
        assert wait_for(lambda: inst.snapshot().frames >= 2)
        inst.request_source("b")
        time.sleep(delay)                     # while the playing thread takes "b" ...
        inst.request_source("a")              # ... the user chooses "a": "a" must play
        assert wait_for(lambda: inst.snapshot().source.startswith(f"recording {recs['a']} ") and inst._request is None
                        and inst.snapshot().frames >= 2, timeout=5)
        time.sleep(0.5)
        assert inst.snapshot().source.startswith(f"recording {recs['a']} ")
    finally:
        inst.stop()
