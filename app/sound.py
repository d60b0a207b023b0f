"""The instrument's sound on the machine that runs it, through sounddevice (PortAudio).

The five samples are the WAVs in ``sounds/`` (``scripts/make_sounds.py`` makes them). Whether
there is an output device is checked once, at start: with none (a server, a container, CI) the
app logs one warning and plays silently here; the browser still plays the notes
(:mod:`app.browser_audio`). Notes are mixed in the PortAudio callback, so they overlap.
"""

from __future__ import annotations

import logging
import threading
import wave
from pathlib import Path

import numpy as np

from tracker.model import FINGERS

from .config import SoundConfig

log = logging.getLogger("app")
SOUNDS = Path(__file__).resolve().parents[1] / "sounds"


def sound_paths(folder: Path = SOUNDS) -> list[Path]:
    """The five WAVs, thumb to pinky (``N_finger_NOTE.wav``)."""
    paths = []
    for i, f in enumerate(FINGERS):
        found = sorted(folder.glob(f"{i}_{f}_*.wav"))
        if not found:
            raise FileNotFoundError(f"{folder}: no sound for the {f} ({i}_{f}_*.wav); "
                                    "run scripts/make_sounds.py")
        paths.append(found[0])
    return paths


def read_wav(path: Path) -> tuple[np.ndarray, int]:
    """A 16-bit mono WAV as float32 in [-1, 1], and its sample rate."""
    with wave.open(str(path), "rb") as w:
        if w.getsampwidth() != 2 or w.getnchannels() != 1:
            raise ValueError(f"{path}: expected 16-bit mono PCM")
        rate = w.getframerate()
        data = np.frombuffer(w.readframes(w.getnframes()), dtype="<i2")
    return data.astype(np.float32) / 32768.0, rate


def load_samples(folder: Path = SOUNDS) -> list[np.ndarray]:
    """The five samples, float32 mono, thumb to pinky."""
    return [read_wav(p)[0] for p in sound_paths(folder)]


class LocalSound:
    """Plays notes on this machine's default output device, or stays silent without one.

    Parameters
    ----------
    samples : five float32 arrays at ``config.samplerate``.
    config : SoundConfig
    enabled : False never touches the audio system (``--no-local-sound``).

    Attributes
    ----------
    available : bool
        Whether an output stream is running.
    reason : str
        Why not, when it is not.
    """

    def __init__(self, samples: list[np.ndarray], config: SoundConfig = SoundConfig(),
                 enabled: bool = True):
        self.samples, self.config = samples, config
        self.volume = config.volume
        self.muted = False
        self.available, self.reason = False, "disabled"
        self._voices: list[list] = []            # [sample, position, gain]
        self._lock = threading.Lock()
        self._stream = None
        if enabled:
            self._start()

    def _start(self) -> None:
        c = self.config
        try:
            import sounddevice as sd
        except OSError as e:                      # libportaudio2 missing
            self.reason = f"PortAudio is not available ({e})"
        else:
            try:
                sd.check_output_settings(samplerate=c.samplerate, channels=1, dtype="float32")
                self._stream = sd.OutputStream(samplerate=c.samplerate, channels=1, dtype="float32",
                                               blocksize=c.blocksize, latency=c.latency,
                                               callback=self._callback)
                self._stream.start()
                self.available, self.reason = True, ""
            except Exception as e:  # noqa: BLE001 - PortAudioError, ValueError: no usable device
                self.reason = " ".join(str(e).split()) or type(e).__name__
                self._stream = None
        if not self.available:
            log.warning("no sound output device here (%s): playing silently on this machine; "
                        "the browser plays the notes once you click 'Enable sound'", self.reason)

    def _callback(self, out, frames, time_info, status) -> None:  # PortAudio's thread
        out.fill(0.0)
        mix = out[:, 0]
        with self._lock:
            keep = []
            for voice in self._voices:
                sample, pos, gain = voice
                n = min(frames, len(sample) - pos)
                mix[:n] += sample[pos:pos + n] * gain
                voice[1] = pos + n
                if voice[1] < len(sample):
                    keep.append(voice)
            self._voices = keep
        np.clip(mix, -1.0, 1.0, out=mix)

    def play(self, index: int, velocity: float) -> bool:
        """Start note ``index`` (0 thumb .. 4 pinky) at ``velocity`` 0..1; False when silent."""
        if not self.available or self.muted:
            return False
        gain = float(np.clip(velocity, 0.0, 1.0)) * self.volume
        with self._lock:
            self._voices.append([self.samples[index], 0, gain])
            del self._voices[:-self.config.max_voices]
        return True

    def close(self) -> None:
        if self._stream is not None:
            try:
                self._stream.stop()
                self._stream.close()
            except Exception as e:  # noqa: BLE001 - closing must not raise
                log.debug("closing the sound stream: %s", e)
            self._stream = None
        self.available = False
