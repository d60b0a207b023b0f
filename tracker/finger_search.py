"""Each finger on a coarse grid of flexions (beyond the paper; used by tracker.refine).

A local refinement cannot fold a finger that a start left straight, nor unfold one: a folded
finger's data lie in front of the palm, far from the straight model finger. Here each finger is
tried at the flexions of a coarse grid with the others held, all five at once in numpy (the
candidates' distances compiled, tracker.kernels), and set to the one that explains the frame
best.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from .camera import project
from .chains import FingerChains
from .config import RefineConfig
from .fit import SkinDistance
from .kernels import capsule_group_distance
from .model import FINGERS, FOREARM_BONE, HandModel, Pose, euler_to_matrix

if TYPE_CHECKING:
    from .refine import FrameData


class FingerSearch:
    """The per-finger grid search of one model (:meth:`__call__`).

    Parameters
    ----------
    model : HandModel
    config : RefineConfig
        Its ``search_grid_deg``, ``search_thumb_deg``, ``data_cap_m``, ``score_scales`` and
        ``free_space_margin_m``.
    skin : SkinDistance
    chains : FingerChains
    """

    def __init__(self, model: HandModel, config: RefineConfig, skin: SkinDistance, chains: FingerChains):
        self.model, self.cfg, self.skin, self.chains = model, config, skin, chains
        self._M = np.diag([-1.0, 1.0, 1.0]) if model.mirrored else np.eye(3)
        self._grid = None                       # the grid's fixed values (built at first use)

    def __call__(self, pose: Pose, frame: FrameData, held: list[str] | tuple = (),
                 last: Pose | None = None, tips: dict | None = None) -> Pose:
        """Each finger tried at the flexions of a coarse grid (RefineConfig.search_grid_deg),
        the others held, and set to the one that explains the frame best; the fingers named in
        ``held`` are left as they are. ``last``: a pose (the last frame's, moved on as the
        motion predicts) whose fingers, abduction included, are tried too. ``tips``: detected
        tips (finger: camera-frame point, m) their fingers agree with; such a finger takes no
        flexion that puts its tip farther from it than ``search_tip_gate_m`` (or than it is).

        The local refinement cannot fold a finger that a start left straight (a folded
        finger's data lie in front of the palm, far from the straight model finger), nor
        unfold one; on a grid the fingers are searched one at a time, all five at once in
        numpy. A candidate's cost: the mean capped distance of the hand's points to the skin
        with the finger so, plus the share of the finger's axis points that lie off the hand
        or in front of its surface.
        """
        cfg, K, ch = self.cfg, frame.K, self.chains
        kin = self.model.forward(pose)
        p = frame.dense
        cap = cfg.data_cap_m
        d_rigid = np.abs(self.skin.rigid_only_distance(p, kin))
        # the forearm's points say nothing of the fingers and would drown them out
        on_forearm = d_rigid[self.skin.rigid_bones.tolist().index(FOREARM_BONE)] < d_rigid.min(0) + 1e-9
        p, d_rigid = p[~on_forearm], d_rigid.min(0)[~on_forearm]
        sk = self.skin
        d_fing = capsule_group_distance(p, *sk.segments(kin), sk.seg_len ** 2, sk.r0, sk.r1 - sk.r0, 3)   # (N, 5)
        # the nearest skin other than each finger
        # (for the nearest finger, the second nearest)
        two = np.partition(d_fing, 1, axis=1)
        mine = np.arange(5) == np.argmin(d_fing, axis=1)[:, None]
        others = np.minimum(d_rigid[:, None], np.where(mine, two[:, 1:2], two[:, :1]))
        free0 = ch.free_of(pose.angles)
        grid = self._search_grid(free0)                              # (5, B, 3)
        if last is not None:
            # a finger the stages put wrong in abduction too (between its neighbours, where a
            # straight finger lies off the hand) is only explained there folded: the grid,
            # at that abduction, would fold it
            grid = np.concatenate([grid, ch.free_of(last.angles)[:, None]], axis=1)
        B = grid.shape[1]
        J = ch.joints(grid)                                           # (5, B, 4, 3), right hand
        RGM = euler_to_matrix(*pose.rotation) @ self._M
        Jc = J @ RGM.T + pose.palm_center                             # camera frame
        a, b = Jc[:, :, :3], Jc[:, :, 1:]
        ab = b - a
        ln = np.linalg.norm(ab, axis=-1, keepdims=True)
        seg = self.skin.seg_len.reshape(5, 1, 3, 1)
        ab = ab / np.maximum(ln, 1e-12) * seg                         # the distal axis ends short
        r0 = self.skin.r0.reshape(5, 1, 3)
        r1 = self.skin.r1.reshape(5, 1, 3)
        # the (5 B 3) candidate capsules, a candidate finger's three together
        d_cand = capsule_group_distance(p, a.reshape(-1, 3), ab.reshape(-1, 3),
                                        np.broadcast_to(seg[..., 0] ** 2, (5, B, 3)).ravel(),
                                        np.broadcast_to(r0, (5, B, 3)).ravel(),
                                        np.broadcast_to(r1 - r0, (5, B, 3)).ravel(), 3).reshape(len(p), 5, B)
        data = np.minimum(np.minimum(d_cand, others[:, :, None]), cap).mean(0) / cfg.score_scales[0]
        # the candidate fingers' axis points off the hand, or in front of what is seen there
        ts = np.linspace(0.25, 1.0, 4)
        X = (a[:, :, :, None] + ts[:, None] * ab[:, :, :, None]).reshape(5, B, -1, 3)
        uv = project(X, K)
        ui = np.rint(uv[..., 0]).astype(int)
        vi = np.rint(uv[..., 1]).astype(int)
        inside = (ui >= 0) & (ui < K.width) & (vi >= 0) & (vi < K.height)
        ui, vi = np.clip(ui, 0, K.width - 1), np.clip(vi, 0, K.height - 1)
        off = ~(inside & frame.mask[vi, ui])
        d_obs = frame.depth_mm[vi, ui] * 1e-3
        front = ~off & (d_obs > 0) & (d_obs > -X[..., 2] + cfg.free_space_margin_m)
        cost = data + (off | front).mean(-1) / cfg.score_scales[1]
        for f, t in (tips or {}).items():
            # a detected tip the finger agrees with: no flexion that takes the model's tip away
            # from it. In 3D: a finger folding toward the camera hardly moves its tip in the
            # image, and the costs above hardly tell a 30 deg fold from a neighbour's points
            i = FINGERS.index(f)
            d = np.linalg.norm(Jc[i, :, 3] - np.asarray(t, float), axis=-1)
            cost[i, d > max(cfg.search_tip_gate_m, d[0])] = np.inf
        best = np.argmin(cost, axis=1)
        best[[FINGERS.index(f) for f in held]] = 0                   # grid[:, 0]: as they are
        out = pose.copy()
        out.angles = ch.angles_of(grid[np.arange(5), best], pose.angles)
        return out

    def _search_grid(self, free0: np.ndarray) -> np.ndarray:
        """Candidate free angles (5, B, 3) of the five fingers: the current ones, and each
        finger's grid of flexions (RefineConfig.search_grid_deg; the thumb's of
        search_thumb_deg with its abduction), inside the limits."""
        ch, cfg = self.chains, self.cfg
        if self._grid is None:          # the grid's fixed values; NaN: the current angle
            fl = np.radians(np.asarray(cfg.search_grid_deg, float))
            f0, f1 = np.meshgrid(fl, fl, indexing="ij")
            th = [np.radians(np.asarray(v, float)) for v in cfg.search_thumb_deg]
            t0, ta, t1 = np.meshgrid(*th, indexing="ij")
            grid = np.full((5, max(f0.size, t0.size) + 1, 3), np.nan)
            grid[1:, 1:1 + f0.size, 0] = f0.ravel()
            grid[1:, 1:1 + f0.size, 2] = f1.ravel()
            grid[0, 1:1 + t0.size] = np.stack([t0.ravel(), ta.ravel(), t1.ravel()], 1)
            self._grid = grid
        grid = np.where(np.isnan(self._grid), free0[:, None], self._grid)
        return np.clip(grid, ch.lo[:, None], ch.hi[:, None])
