#!/usr/bin/env python3
"""Synthesize the instrument's five water-like tones into ``sounds/`` (44.1 kHz, 16-bit mono).

Each tone is a drop falling into water, tuned to one note of a major pentatonic scale
(C5 D5 E5 G5 A5, thumb to pinky): a sine whose pitch rises quickly as the bubble closes,
an inharmonic partial like a struck glass of water, a slow wobble, a short splash of filtered
noise, and an exponential decay. The output is deterministic (seeded), so re-running this
script reproduces the committed files byte for byte.

Usage: python scripts/make_sounds.py [--out sounds]
"""

from __future__ import annotations

import argparse
import sys
import wave
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from app.config import NOTE_MIDI, NOTE_NAMES  # noqa: E402
from tracker.model import FINGERS  # noqa: E402

RATE = 44100
DURATION_S = 1.1


def midi_to_hz(m: float) -> float:
    return 440.0 * 2 ** ((m - 69) / 12)


def drop(freq: float, rate: int = RATE, duration: float = DURATION_S, seed: int = 0) -> np.ndarray:
    """One water-drop tone at ``freq`` Hz, float in [-1, 1]."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(rate * duration)) / rate
    # pitch: starts a fifth low and rises to the note within ~60 ms (the bubble's resonance)
    glide = 1.0 - 0.33 * np.exp(-t / 0.018)
    wobble = 1.0 + 0.004 * np.sin(2 * np.pi * 5.5 * t)
    phase = 2 * np.pi * np.cumsum(freq * glide * wobble) / rate
    body = np.sin(phase) * np.exp(-t / 0.32)
    partial = 0.28 * np.sin(2.76 * phase + 0.3) * np.exp(-t / 0.09)
    shimmer = 0.10 * np.sin(4.1 * phase) * np.exp(-t / 0.04)
    # the splash: a few ms of noise, low-passed by a short moving average
    noise = rng.standard_normal(len(t)) * np.exp(-t / 0.006)
    splash = 0.25 * np.convolve(noise, np.ones(6) / 6, mode="same")
    attack = 1.0 - np.exp(-t / 0.0015)
    x = (body + partial + shimmer) * attack + splash
    fade = np.clip((duration - t) / 0.08, 0.0, 1.0)         # no click at the end
    x *= fade
    return x / np.max(np.abs(x)) * 0.89


def write_wav(path: Path, x: np.ndarray, rate: int = RATE) -> None:
    pcm = np.round(np.clip(x, -1.0, 1.0) * 32767).astype("<i2")
    with wave.open(str(path), "wb") as w:
        w.setnchannels(1)
        w.setsampwidth(2)
        w.setframerate(rate)
        w.writeframes(pcm.tobytes())


def sound_files(out: Path) -> dict[str, Path]:
    """The WAV path of each finger's note."""
    return {f: out / f"{i}_{f}_{NOTE_NAMES[i]}.wav" for i, f in enumerate(FINGERS)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "sounds"), help="folder (default: sounds/)")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for i, (finger, path) in enumerate(sound_files(out).items()):
        write_wav(path, drop(midi_to_hz(NOTE_MIDI[i]), seed=i))
        print(f"wrote {path} ({NOTE_NAMES[i]}, {midi_to_hz(NOTE_MIDI[i]):.1f} Hz, {finger})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
