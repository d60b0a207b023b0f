"""MIDI out (through mido's port API with a fake backend where there is no ALSA sequencer, and
the real rtmidi where there is one), OSC out to a plain UDP listener, and both from the app."""

import json
import os
import signal
import socket
import struct
import time

import numpy as np
import pytest

from app.config import MidiConfig
from app.gestures import Note
from app.midi import VIRTUAL, MidiUnavailable, open_midi
from app.osc import OscOut, parse_target
from app.outputs import FrameOut, Outputs
from app.process import AppProcess
from app.serve import free_port

from .fakes import wait_for

FAKE = "tests.fake_midi"
HAS_SEQUENCER = os.path.exists("/dev/snd/seq")


def frame(notes=(), released=(), levels=(0.0, 0.1, 0.2, 0.3, 0.4), found=True, ok=True):
    return FrameOut(1.0, time.perf_counter(), found, ok, np.array(levels, float), list(notes), list(released))


def note(i, velocity):
    return Note(("thumb", "index", "middle", "ring", "pinky")[i], i, 1.0, velocity, 0.05)


# --------------------------------------------------------------------------- MIDI

def test_midi_notes_and_flexions_reach_a_program_on_the_virtual_port():
    import mido

    out = open_midi(VIRTUAL, channel=3, backend=FAKE)
    assert out.name == "MIDI virtual port 'Water Oscillator', channel 3"
    synth = mido.Backend(FAKE).open_input("Water Oscillator")        # another program connects
    try:
        out.send(frame([note(1, 0.5)]))
        out.send(frame(levels=(0.0, 0.1, 0.25, 0.3, np.nan)))          # only changes are sent
        out.send(frame(released=[1], found=False))                     # no hand: no CC
        out.send(frame([note(4, 1.0), note(0, 0.001)]))
        out.close()                                                    # sounding notes released
        got = [(m.type, m.channel, getattr(m, "note", getattr(m, "control", None)),
                getattr(m, "velocity", getattr(m, "value", None))) for m in synth.iter_pending()]
    finally:
        synth.close()
    assert got[0] == ("note_on", 2, 74, 64)                            # D5, velocity 0.5 -> 64
    assert got[1:6] == [("control_change", 2, 20 + i, v) for i, v in enumerate((0, 13, 25, 38, 51))]
    assert got[6] == ("control_change", 2, 22, 32)
    assert got[7] == ("note_off", 2, 74, 0)
    assert got[8:10] == [("note_on", 2, 81, 127), ("note_on", 2, 72, 1)]   # never velocity 0 (a note-off)
    assert got[10] == ("control_change", 2, 22, 25)                   # the one CC that changed
    assert sorted(got[11:]) == [("note_off", 2, 72, 0), ("note_off", 2, 81, 0)]


def test_midi_to_an_existing_port_and_the_errors():
    out = open_midi("Synth 1", backend=FAKE)
    assert out.name == "MIDI port 'Synth 1', channel 1"
    out.close()
    with pytest.raises(MidiUnavailable, match=r"^no MIDI output port named 'Nope' \(ports: 'Synth 1'\)$"):
        open_midi("Nope", backend=FAKE)
    with pytest.raises(ValueError, match="1 to 16"):
        open_midi(VIRTUAL, channel=17, backend=FAKE)
    with pytest.raises(MidiUnavailable, match=r"^no MIDI output \(No module named 'tests.no_such_backend'\)$"):
        open_midi(VIRTUAL, backend="tests.no_such_backend")


@pytest.mark.skipif(HAS_SEQUENCER, reason="this machine has an ALSA sequencer: the real port is tested")
def test_without_an_alsa_sequencer_midi_is_one_line(capfd):
    with pytest.raises(MidiUnavailable) as e:
        open_midi(VIRTUAL)                                  # the real python-rtmidi backend
    text = str(e.value)
    assert text.startswith("no MIDI output: this machine has no ALSA sequencer") and "\n" not in text
    assert "ALSA lib" not in capfd.readouterr().err        # ALSA's own print-out is silenced


@pytest.mark.skipif(not HAS_SEQUENCER, reason="no ALSA sequencer here (/dev/snd/seq); the fake backend stands in")
def test_the_real_virtual_port_delivers_notes():
    import mido

    out = open_midi(VIRTUAL)
    name = next(n for n in mido.get_input_names() if "Water Oscillator" in n)
    with mido.open_input(name) as synth:
        out.send(frame([note(2, 0.75)]))
        out.send(frame(released=[2]))
        time.sleep(0.2)
        got = [(m.type, m.note, m.velocity) for m in synth.iter_pending() if m.type != "control_change"]
    out.close()
    assert got == [("note_on", 76, 95), ("note_off", 76, 0)]


# --------------------------------------------------------------------------- OSC

def parse_osc(dgram: bytes) -> tuple[str, list]:
    """A plain OSC 1.0 message parser: address, type tags, int32 / float32 / string arguments."""
    def string(at: int) -> tuple[str, int]:
        end = dgram.index(b"\0", at)
        return dgram[at:end].decode(), (end + 4) & ~3
    address, at = string(0)
    tags, at = string(at)
    args = []
    for tag in tags[1:]:
        if tag == "i":
            args.append(struct.unpack(">i", dgram[at:at + 4])[0])
            at += 4
        elif tag == "f":
            args.append(struct.unpack(">f", dgram[at:at + 4])[0])
            at += 4
        elif tag == "s":
            value, at = string(at)
            args.append(value)
        else:
            raise ValueError(f"unexpected OSC type tag {tag!r}")
    return address, args


def listener() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.2)
    return sock


def received(sock: socket.socket, within: float = 1.0) -> list[tuple[str, list]]:
    """The messages that arrive until none comes for 0.2 s, or for at most ``within`` s."""
    out, t0 = [], time.monotonic()
    while time.monotonic() - t0 < within:
        try:
            out.append(parse_osc(sock.recv(4096)))
        except (socket.timeout, BlockingIOError):
            break
    return out


def test_osc_messages_reach_a_plain_udp_listener():
    with listener() as sock:
        osc = OscOut("localhost", sock.getsockname()[1])
        osc.send(frame([note(3, 0.5)], levels=(0.0, 0.5, 1.0, 0.25, np.nan), ok=False))
        osc.send(frame(found=False, ok=False))
        osc.close()
        got = received(sock)
    assert got[0] == ("/wo/note", ["ring", 3, 0.5])
    assert got[1][0] == "/wo/flex" and np.allclose(got[1][1], [0.0, 0.5, 1.0, 0.25, 0.0])
    assert got[2:] == [("/wo/hand", [1, 0]), ("/wo/hand", [0, 0])]


def test_osc_targets_are_checked():
    assert parse_target("127.0.0.1:9000") == ("127.0.0.1", 9000)
    assert parse_target("[::1]:57120") == ("::1", 57120)
    for bad in ("9000", "host:", ":9000", "host:0", "host:70000", "host:x"):
        with pytest.raises(ValueError, match="--osc must be HOST:PORT"):
            parse_target(bad)
    with pytest.raises(ValueError, match="not a known host name or address"):
        OscOut("no-such-host.invalid", 9000)


def test_a_failing_output_is_a_message_and_the_others_go_on():
    reports, got = [], []

    class Broken:
        name = "OSC 127.0.0.1:1"

        def send(self, frame):
            raise OSError("Network is unreachable")

        def close(self):
            pass

    class Good:
        name = "good"

        def send(self, frame):
            got.append(frame)

        def close(self):
            pass

    outs = Outputs([Broken(), Good()], report=lambda level, text: reports.append((level, text)))
    assert outs.latency_ms() is None
    outs.send(frame([note(0, 0.5)]))
    assert reports == [("warning", "sending to OSC 127.0.0.1:1 failed: OSError: Network is unreachable")]
    assert len(got) == 1 and outs.latency_ms()["notes"] == 1 and 0 <= outs.latency_ms()["median"] < 1000


# --------------------------------------------------------------------------- from the app

@pytest.mark.slow
def test_the_app_sends_notes_and_flexions_over_osc_and_midi(tmp_path):
    """``python -m app --source synthetic --osc 127.0.0.1:PORT --midi``: a plain UDP listener
    gets the notes, the flexions and the hand; the MIDI port (the fake backend: this machine
    has no ALSA sequencer) gets a note-on with a velocity and a note-off for each note."""
    midi_log = tmp_path / "midi.jsonl"
    with listener() as sock:
        port = sock.getsockname()[1]
        app = AppProcess(["--source", "synthetic", "--port", free_port(), "--no-local-sound",
                          "--osc", f"127.0.0.1:{port}", "--midi", "--stats", "3"], tmp_path / "app.log",
                         env={"MIDO_BACKEND": FAKE, "FAKE_MIDI_LOG": str(midi_log)})
        got = []
        try:
            app.url(60)
            assert "OSC out to 127.0.0.1:%d" % port in app.log()
            assert "MIDI virtual port 'Water Oscillator', channel 1 out" in app.log()
            t0 = time.monotonic()
            while sum(a == "/wo/note" for a, _ in got) < 3 and time.monotonic() - t0 < 150:
                got += received(sock)
            assert wait_for(lambda: "frame to note median" in app.log(), 20)
        finally:
            app.stop(signal.SIGTERM, timeout=20)
    assert app.proc.returncode == 0, app.log()
    notes = [args for a, args in got if a == "/wo/note"]
    flex = [args for a, args in got if a == "/wo/flex"]
    hand = [args for a, args in got if a == "/wo/hand"]
    assert len(notes) >= 3 and all(n[0] in ("thumb", "index", "middle", "ring", "pinky") and 0 < n[2] <= 1
                                   for n in notes)
    assert len(flex) > 30 and all(len(f) == 5 and all(0 <= x <= 1 for x in f) for f in flex)
    assert max(max(f) for f in flex) > 0.5                    # the fingers flex on the meters' scale
    assert len(hand) >= len(flex) - 1 and [1, 1] in hand         # (the last frame may be cut)
    sent = [json.loads(line)["bytes"] for line in midi_log.read_text().splitlines()]
    ons = [b for b in sent if b[0] == 0x90 and b[2] > 0]
    offs = [b for b in sent if b[0] == 0x80]
    ccs = {b[1] for b in sent if b[0] == 0xB0}
    assert len(ons) >= 3 and all(b[1] in (72, 74, 76, 79, 81) and 1 <= b[2] <= 127 for b in ons)
    assert len(offs) >= len(ons) - 1 and {b[1] for b in offs} <= {b[1] for b in ons}
    assert ccs == {20, 21, 22, 23, 24}
    line = [s for s in app.log().splitlines() if "frame to note median" in s][-1]
    assert float(line.split("frame to note median ")[1].split()[0]) < 1000
