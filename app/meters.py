"""The page's five finger meters and the calibration prompt, as one HTML element.

Each meter is a bar: the finger's flexion on its calibrated range (0 open, 1 fully flexed),
the firing threshold drawn as a dark line across it, and a flash (a bright bar with a glow)
for a moment after the finger's note. A player sees why a flex did or did not play: it did
not reach the line, or it did and flashed. Above the meters, the calibration's prompt or its
last outcome. The data attributes (``data-level``, ``data-threshold``, ``data-flash``,
``data-calibrated`` per meter; ``data-step`` of the calibration) are what tests read.
"""

from __future__ import annotations

import html

import numpy as np

from tracker.model import FINGERS

from .config import NOTE_NAMES

_COLORS = ("#e41a1c", "#ff7f00", "#d4b000", "#4daf4a", "#377eb8")


def meters_html(levels: np.ndarray | None, thresholds: np.ndarray, flashing: np.ndarray,
                calibrated: tuple[bool, ...], step: str = "", prompt: str = "") -> str:
    """The meters element.

    Parameters
    ----------
    levels : (5,) 0..1 flexions (NaN or None: no hand).
    thresholds : (5,) each threshold's place on its meter, 0..1.
    flashing : (5,) bool, a note fired a moment ago.
    calibrated : which fingers a calibration measured.
    step : the calibration's step ("open", "flex", "done") or "" when none runs.
    prompt : the calibration's prompt or its last outcome.
    """
    levels = np.full(len(FINGERS), np.nan) if levels is None else np.asarray(levels, float)
    rows = []
    for i, f in enumerate(FINGERS):
        level, thr, flash = levels[i], float(thresholds[i]), bool(flashing[i])
        shown = 0.0 if not np.isfinite(level) else float(level)
        color = _COLORS[i]
        glow = f"box-shadow:0 0 8px 2px {color};" if flash else ""
        fill = (f'<div style="position:absolute;left:0;top:0;bottom:0;width:{100 * shown:.1f}%;'
                f'background:{color};opacity:{1.0 if flash else 0.55};{glow}border-radius:3px"></div>')
        line = (f'<div class="wo-threshold" style="position:absolute;left:{100 * thr:.1f}%;top:-3px;'
                f'bottom:-3px;width:2px;background:#222"></div>')
        mark = "" if calibrated[i] else '<span title="not calibrated" style="opacity:0.5">*</span>'
        rows.append(
            f'<div class="wo-meter" data-finger="{f}" data-level="{"" if not np.isfinite(level) else f"{level:.3f}"}" '
            f'data-threshold="{thr:.3f}" data-flash="{int(flash)}" data-calibrated="{int(calibrated[i])}" '
            f'style="display:flex;align-items:center;gap:0.5em;margin:0.25em 0">'
            f'<span style="width:5.2em;color:{color};font-weight:600">{f}{mark}</span>'
            f'<span style="width:1.8em;opacity:0.7">{NOTE_NAMES[i]}</span>'
            f'<div style="position:relative;flex:1;height:12px;background:#e9ecef;border-radius:3px">'
            f'{fill}{line}</div></div>')
    head = ('<div style="font-weight:600;margin-bottom:0.2em">Fingers '
            '<span style="font-weight:400;opacity:0.7">(bar: flexion; line: where a note fires)</span></div>')
    calib = (f'<div id="wo-calibration" data-step="{html.escape(step)}" '
             f'style="margin:0.2em 0 0.3em 0;{"font-weight:600;color:#1c7ed6" if step else "opacity:0.75"}">'
             f'{html.escape(prompt)}</div>') if (step or prompt) else \
        '<div id="wo-calibration" data-step="" style="display:none"></div>'
    return (f'<div id="wo-meters" style="font-family:sans-serif;font-size:0.8em;padding-right:0.9em">{head}{calib}'
            + "".join(rows) + "</div>")
