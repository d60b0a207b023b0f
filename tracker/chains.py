"""The five finger chains of a hand model, batched for many candidate angle sets.

Each finger is a chain of three segments with 3 free angles (the paper's section 4: the coupling
of the assets table sets the rest); the pose stage's CCD (section 8.2), the whole-pose
refinement and the start candidates all evaluate chains for many candidates at once, in numpy.
"""

from __future__ import annotations

import numpy as np

from .model import FINGERS, HandModel, apply_coupling, finger_angle_slots


class FingerChains:
    """The five finger chains of a model, batched: fingertips and phalanges for many angle sets.

    Each chain has free angles (flex0, abd0, flex1); the coupling gives abd1 = c_a * abd0 and
    flex2 = c_f * flex1 (DIP = 2/3 PIP; thumb MCP abduction and IP flexion).
    """

    def __init__(self, model: HandModel):
        self.model = model
        t = model.table
        self.base_p = np.array([model.base[f][0] for f in FINGERS])          # (5, 3)
        self.base_R = np.array([model.base[f][1] for f in FINGERS])          # (5, 3, 3)
        self.lengths = np.array([model.lengths[f] for f in FINGERS])         # (5, 3)
        self.radii = np.array([model.radii[f] for f in FINGERS])             # (5, 4)
        slots = [finger_angle_slots(f) for f in FINGERS]
        self.free = np.array([[s[0][0], s[0][1], s[1][0]] for s in slots])   # (5, 3) angle ids
        ratio = {d: (src, r) for d, src, r in t.coupling}
        self.c_abd1 = np.zeros(5)
        self.c_flex2 = np.zeros(5)
        for i, s in enumerate(slots):
            if s[1][1] is not None:
                src, r = ratio.get(s[1][1], (None, 0.0))
                self.c_abd1[i] = r if src == s[0][1] else 0.0
            src, r = ratio[s[2][0]]
            assert src == s[1][0], "the distal flexion must be coupled to the middle one"
            self.c_flex2[i] = r
        self.lo = np.radians(t.lower_deg)[self.free]                          # (5, 3)
        self.hi = np.radians(t.upper_deg)[self.free]
        # free (f0, a0, f1) -> (f0, a0, a1, f1, f12) with the coupling, per chain
        self._angle_map = np.zeros((5, 3, 5))
        self._angle_map[:, 0, 0] = self._angle_map[:, 1, 1] = self._angle_map[:, 2, 3] = 1.0
        self._angle_map[:, 1, 2] = self.c_abd1
        self._angle_map[:, 2, 4] = 1.0 + self.c_flex2
        self._L = self.lengths.T[:, :, None, None]                           # (3, 5, 1, 1)

    def local_joints(self, free: np.ndarray) -> np.ndarray:
        """Joints 1 to 3 (PIP, DIP, tip) in each finger's base frame, where its MCP is the
        origin, for free angles (5, B, 3): an array (3, 5, B, 3) of (coordinate, chain,
        candidate, joint).

        Written out in closed form (no per-candidate matrix products): in the frame of the
        first phalanx the chain is j1 = L0 e_y, then two segments of directions
        (s_a1 cos f, c_a1 cos f, sin f) at f = f1 and f1 + f2.
        """
        # the five angles (f0, a0, a1, f1, f12) of each chain, their sines and cosines
        ang = free @ self._angle_map
        sn, cs = np.sin(ang), np.cos(ang)
        sf, sa, sa1, s1, s12 = sn.transpose(2, 0, 1)[..., None]
        cf, ca, ca1, c1, c12 = cs.transpose(2, 0, 1)[..., None]
        L0, L1, L2 = self._L
        # joints 1..3 in the first phalanx's frame (j1 = L0 e_y)
        Q = np.zeros((3,) + ang.shape[:2] + (3,))
        X, Y, Z = Q
        Y[..., 0] = L0[..., 0]
        X[..., 1:2], Y[..., 1:2], Z[..., 1:2] = L1 * sa1 * c1, L0 + L1 * ca1 * c1, L1 * s1
        X[..., 2:] = X[..., 1:2] + L2 * sa1 * c12
        Y[..., 2:] = Y[..., 1:2] + L2 * ca1 * c12
        Z[..., 2:] = Z[..., 1:2] + L2 * s12
        # M0 = Rz(-a0) Rx(f0), applied entry by entry
        out = np.empty_like(Q)
        saY, saZ = sa * Y, sa * Z
        out[0] = ca * X + cf * saY - sf * saZ
        out[1] = -sa * X + ca * (cf * Y - sf * Z)
        out[2] = sf * Y + cf * Z
        return out

    def joints(self, free: np.ndarray) -> np.ndarray:
        """Joint positions (5, B, 4, 3) in the right-hand frame for free angles (5, B, 3)."""
        J = self.local_joints(free)
        local = np.zeros(J.shape[1:3] + (4, 3))
        local[:, :, 1:] = J.transpose(1, 2, 3, 0)                       # the MCP at the origin
        return np.einsum("fij,fbkj->fbki", self.base_R, local) + self.base_p[:, None, None]

    def reach(self, target: np.ndarray, samples: int = 96) -> np.ndarray:
        """Closed-form start for eq. (9): free angles (5, 3) putting each tip on ``target`` (5, 3).

        The MCP-to-tip distance depends only on the middle flexion f1 (for the fingers; the
        thumb's small coupled MCP abduction is ignored here), so f1 is found by a 1D search
        on that distance; abduction and flexion of the first joint then point the chain at the
        target. Results are clipped to the limits (CCD then refines them).
        """
        w = np.einsum("fji,fj->fi", self.base_R, target - self.base_p)    # base frame
        d = np.linalg.norm(w, axis=1)
        f1 = self.lo[:, 2, None] + (self.hi - self.lo)[:, 2, None] * np.linspace(0, 1, samples)[None]
        f12 = f1 * (1 + self.c_flex2[:, None])
        L = self.lengths
        qy = L[:, 0, None] + L[:, 1, None] * np.cos(f1) + L[:, 2, None] * np.cos(f12)
        qz = L[:, 1, None] * np.sin(f1) + L[:, 2, None] * np.sin(f12)
        k = np.argmin(np.abs(np.hypot(qy, qz) - d[:, None]), axis=1)
        r = np.arange(5)
        qn = np.hypot(qy[r, k], qz[r, k])
        f0 = np.arcsin(np.clip(w[:, 2] / qn, -1, 1)) - np.arctan2(qz[r, k], qy[r, k])
        a0 = np.arctan2(w[:, 0], w[:, 1])
        return np.clip(np.stack([f0, a0, f1[r, k]], 1), self.lo, self.hi)

    def angles_of(self, free: np.ndarray, angles: np.ndarray) -> np.ndarray:
        """Write free angles (5, 3) into a 21-angle vector and apply the coupling."""
        out = np.array(angles, float, copy=True)
        out[self.free] = free
        return apply_coupling(out, self.model.table)

    def free_of(self, angles: np.ndarray) -> np.ndarray:
        return np.asarray(angles)[self.free]


class ChainSegments:
    """The three tapered phalanx segments of each chain (radii (5, 4), lengths (5, 3)), for
    point-to-surface distances of many candidate chains at once."""

    def __init__(self, radii: np.ndarray, lengths: np.ndarray):
        self.r0 = radii[:, None, :3, None]                       # (5, 1, 3, 1)
        self.dr = (radii[:, 1:] - radii[:, :3])[:, None, :, None]
        self.inv_l2 = 1.0 / np.maximum(lengths * lengths, 1e-12)[:, None, :, None]
        self.l2 = (lengths * lengths)[:, None, :, None]

    def distance(self, p, origin: float, joints):
        """Distance (5, B, N) of points ``p`` (components (3, 5, 1, 1, N)) to the surfaces of
        the chains from ``origin`` (the MCP, 0 in the base frame) through the next three
        ``joints`` (components (3, 5, B, 3)): the nearest of the three segments, minus its
        radius."""
        a = np.concatenate([np.full(joints.shape[:3] + (1,), origin), joints[..., :2]], -1)
        ab = (joints - a)[..., None]                             # (3, 5, B, 3, 1)
        ap = p - a[..., None]                                    # (3, 5, B, 3, N)
        dot = ap[0] * ab[0] + ap[1] * ab[1] + ap[2] * ab[2]
        t = np.clip(dot * self.inv_l2, 0.0, 1.0)
        # |ap - t ab|^2, with |ab| the (fixed) segment length
        d2 = ap[0] * ap[0] + ap[1] * ap[1] + ap[2] * ap[2] - t * (2.0 * dot - t * self.l2)
        d = np.sqrt(np.maximum(d2, 0.0))
        return np.min(np.abs(d - (self.r0 + self.dr * t)), axis=2)
