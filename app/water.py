"""The water surface: a damped 2D wave equation that the five notes strike.

    u_tt = c^2 (u_xx + u_yy) - gamma(x, y) u_t

on a square grid with reflecting (Neumann) edges and a damping ``gamma`` that grows near the
rim, so ripples fade there instead of bouncing. Time stepping is symplectic Euler with the
damping taken implicitly; each call to :meth:`WaterSurface.step` is cut into sub-steps short
enough for the CFL condition (c dt / h < 1 / sqrt(2)), so any frame interval is stable. A very
long interval (a stalled UI) is capped at ``max_step_s``: that time is dropped, not simulated.

A note strikes its oscillator (one of five positions on an arc) with a Gaussian bump whose
height is proportional to the note's velocity, and the oscillator glows for a moment.
"""

from __future__ import annotations

import math

import numpy as np

from .config import WaterConfig


class WaterSurface:
    """A square pool of side ``config.size`` centred on (0, 0), heights ``u`` (n x n).

    Parameters
    ----------
    config : WaterConfig
    hand : "right" | "left"
        The thumb's oscillator is on the side the thumb is seen from the camera (+x for a
        right hand), the pinky's on the other.
    """

    def __init__(self, config: WaterConfig = WaterConfig(), hand: str = "right"):
        self.config = c = config
        self.n = c.n
        self.h = c.size / (c.n - 1)
        ax = np.linspace(-c.size / 2, c.size / 2, c.n)
        self.x, self.y = np.meshgrid(ax, ax, indexing="xy")       # (n, n), y along rows
        self.u = np.zeros((c.n, c.n))
        self.v = np.zeros((c.n, c.n))
        rim = np.minimum.reduce([self.x + c.size / 2, c.size / 2 - self.x,
                                 self.y + c.size / 2, c.size / 2 - self.y])
        ramp = np.clip(1.0 - rim / max(c.rim_width * c.size, 1e-9), 0.0, 1.0)
        self.gamma = c.damping + c.rim_damping * ramp ** 2
        self.glow = np.zeros(5)
        self.time = 0.0
        self.set_hand(hand)

    # ---- geometry
    def set_hand(self, hand: str) -> None:
        """Place the five oscillators for a ``"right"`` or ``"left"`` hand."""
        c = self.config
        half = math.radians(c.arc_span_deg) / 2
        # an arc bulging toward -y (the viewer, in the page), thumb at +x first
        angles = np.linspace(-math.pi / 2 + half, -math.pi / 2 - half, 5)
        if hand == "left":
            angles = angles[::-1]
        self.positions = np.stack([c.arc_radius * np.cos(angles),
                                   c.arc_center_y + c.arc_radius * np.sin(angles)], axis=1)

    @property
    def faces(self) -> np.ndarray:
        """(2 (n-1)^2, 3) triangles of the grid, counter-clockwise seen from +z."""
        n = self.n
        i = np.arange(n - 1)
        a = (i[:, None] * n + i[None, :]).ravel()          # row-major vertex ids
        quads = np.stack([a, a + 1, a + n + 1, a + n], axis=1)
        return np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]).astype(np.uint32)

    def vertices(self, height_gain: float = 1.0) -> np.ndarray:
        """(n^2, 3) surface points (x, y, height), row-major like :attr:`faces`."""
        return np.stack([self.x.ravel(), self.y.ravel(), self.u.ravel() * height_gain], axis=1)

    # ---- dynamics
    def _laplacian(self, u: np.ndarray) -> np.ndarray:
        p = np.pad(u, 1, mode="edge")                        # Neumann: zero normal slope
        return (p[:-2, 1:-1] + p[2:, 1:-1] + p[1:-1, :-2] + p[1:-1, 2:] - 4 * u) / self.h ** 2

    @property
    def max_substep(self) -> float:
        """Longest stable sub-step (s)."""
        return self.config.cfl * self.h / max(self.config.wave_speed, 1e-9)

    def step(self, dt: float) -> int:
        """Advance by ``dt`` seconds (capped at ``max_step_s``); returns the sub-steps taken."""
        dt = min(float(dt), self.config.max_step_s)
        if not dt > 0:            # also catches NaN
            return 0
        n_sub = max(1, math.ceil(dt / self.max_substep))
        sub = dt / n_sub
        c2 = self.config.wave_speed ** 2
        for _ in range(n_sub):
            self.v = (self.v + sub * c2 * self._laplacian(self.u)) / (1.0 + sub * self.gamma)
            self.u += sub * self.v
        self.glow *= math.exp(-dt / self.config.glow_decay_s)
        self.time += dt
        return n_sub

    def strike(self, index: int, velocity: float) -> None:
        """Excite oscillator ``index`` (0 thumb .. 4 pinky) with a note of ``velocity`` 0..1."""
        c = self.config
        velocity = float(np.clip(velocity, 0.0, 1.0))
        px, py = self.positions[index]
        r2 = (self.x - px) ** 2 + (self.y - py) ** 2
        self.u += c.strike_height * velocity * np.exp(-r2 / (2 * c.strike_radius ** 2))
        self.glow[index] = max(self.glow[index], velocity)

    def energy(self) -> float:
        """Kinetic plus potential energy of the surface (arbitrary units)."""
        gx, gy = np.diff(self.u, axis=1), np.diff(self.u, axis=0)
        c2 = self.config.wave_speed ** 2
        return float(0.5 * np.sum(self.v ** 2) + 0.5 * c2 * (np.sum(gx ** 2) + np.sum(gy ** 2)) / self.h ** 2)

    def reset(self) -> None:
        self.u[:] = 0.0
        self.v[:] = 0.0
        self.glow[:] = 0.0
