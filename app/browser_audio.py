"""Sound in the browser, so a user of a remote or containerized server hears the notes too.

viser has no audio API and runs no ``<script>`` from HTML elements, but inline event handlers
do run. The page gets two HTML elements:

- the *sound button* (:func:`sound_button_html`): it carries the five WAVs as base64 data; its
  ``onclick`` (the one click browsers require before playing audio) creates an AudioContext,
  decodes the samples and starts a 25 ms poll of the feed. Further clicks mute and unmute the
  tab. It shows how many notes the tab played (``data-played``).
- the *feed* (:func:`feed_html`): the server rewrites it on every note. Its data attributes hold
  a sequence number and the last notes as ``seq:index:gain``, and whether sound is on and the
  volume; its visible part is the note log. The poll plays the notes newer than the last
  sequence number it saw.

Every tab has its own AudioContext and position in the feed, so tabs opened, closed or reloaded
never disturb each other or the server.
"""

from __future__ import annotations

import base64
import html
import time
from dataclasses import dataclass
from pathlib import Path

from tracker.model import FINGERS

from .config import NOTE_NAMES

_COLORS = ("#e41a1c", "#ff7f00", "#d4b000", "#4daf4a", "#377eb8")

# Inline handler: single quotes only (it lives in a double-quoted attribute).
_ENABLE_JS = """(function(btn){
var W = window.__wo;
if (W) { W.muted = !W.muted; W.label(); return; }
var AC = window.AudioContext || window.webkitAudioContext;
if (!AC) { btn.textContent = 'This browser has no Web Audio'; return; }
W = window.__wo = {ctx: new AC(), buffers: [], last: -1, played: 0, muted: false};
W.label = function() {
  var b = document.getElementById('wo-sound-btn'); if (!b) return;
  b.textContent = W.muted ? 'Sound muted in this tab (click to unmute)'
    : 'Sound on in this tab: ' + W.played + ' notes played (click to mute)';
  b.dataset.played = W.played; b.dataset.state = W.muted ? 'muted' : 'on';
};
var box = document.getElementById('wo-samples');
for (var i = 0; i < 5; i++) { (function(i) {
  var bin = atob(box.dataset['s' + i]); var a = new Uint8Array(bin.length);
  for (var k = 0; k < bin.length; k++) a[k] = bin.charCodeAt(k);
  W.ctx.decodeAudioData(a.buffer, function(buf) { W.buffers[i] = buf; });
})(i); }
if (W.ctx.resume) W.ctx.resume();
var f0 = document.getElementById('wo-feed');
W.last = f0 ? +f0.dataset.seq : -1;
W.play = function(i, gain) {
  var buf = W.buffers[i]; if (!buf) return;
  var s = W.ctx.createBufferSource(); s.buffer = buf;
  var g = W.ctx.createGain(); g.gain.value = gain;
  s.connect(g); g.connect(W.ctx.destination); s.start(); W.played++;
};
W.poll = function() {
  var f = document.getElementById('wo-feed'); if (!f) return;
  var seq = +f.dataset.seq;
  if (seq < W.last) W.last = seq;
  if (!(seq > W.last)) return;
  var on = f.dataset.sound === '1', vol = +f.dataset.volume;
  var ev = (f.dataset.events || '').split(',');
  for (var k = 0; k < ev.length; k++) {
    var p = ev[k].split(':'); if (p.length < 3) continue;
    if (+p[0] > W.last && on && !W.muted) W.play(+p[1], +p[2] * vol);
  }
  W.last = seq; W.label();
};
setInterval(W.poll, 25);
W.label();
})(this)"""


def sound_button_html(wav_paths: list[Path]) -> str:
    """The 'Enable sound' button, carrying the five samples."""
    data = " ".join(f'data-s{i}="{base64.b64encode(Path(p).read_bytes()).decode()}"'
                    for i, p in enumerate(wav_paths))
    js = html.escape(" ".join(_ENABLE_JS.split()), quote=True)
    style = ("width:100%;padding:0.55em;border-radius:6px;border:1px solid #1c7ed6;"
             "background:#228be6;color:white;font-weight:600;cursor:pointer")
    return (f'<div id="wo-samples" style="display:none" {data}></div>'
            f'<button id="wo-sound-btn" data-played="0" data-state="off" style="{style}" '
            f'onclick="{js}">Enable sound in this tab</button>')


@dataclass
class LoggedNote:
    """A note as the page shows it."""

    seq: int
    index: int
    velocity: float
    gain: float
    wall: float       # time.time() when it fired


def feed_html(notes: list[LoggedNote], sound_on: bool, volume: float, log_lines: int = 12) -> str:
    """The feed element: data for the tabs' players, and the visible note log (newest first)."""
    seq = notes[-1].seq if notes else 0
    events = ",".join(f"{n.seq}:{n.index}:{n.gain:.3f}" for n in notes)
    rows = []
    for n in reversed(notes[-log_lines:]):
        stamp = time.strftime("%H:%M:%S", time.localtime(n.wall)) + f".{int(n.wall * 1000) % 1000:03d}"
        bar = "&#9679;" * max(1, round(n.velocity * 5))
        rows.append(f'<div class="wo-note" data-finger="{FINGERS[n.index]}" '
                    f'style="display:flex;gap:0.7em"><span style="opacity:0.6">{stamp}</span>'
                    f'<span style="color:{_COLORS[n.index]};font-weight:600;width:4.2em">'
                    f'{FINGERS[n.index]}</span><span style="width:2em">{NOTE_NAMES[n.index]}</span>'
                    f'<span style="color:{_COLORS[n.index]}">{bar}</span></div>')
    if not rows:
        rows.append('<div style="opacity:0.6">no notes yet: flex one finger quickly</div>')
    return (f'<div id="wo-feed" data-seq="{seq}" data-sound="{int(sound_on)}" '
            f'data-volume="{volume:.3f}" data-events="{events}" data-count="{seq}" '
            f'style="font-family:monospace;font-size:0.8em;line-height:1.45">'
            f'<div style="font-weight:600;margin-bottom:0.2em">Notes ({seq} played)</div>'
            + "".join(rows) + "</div>")
