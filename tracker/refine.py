"""Whole-pose refinement against the depth (beyond the paper).

The paper's stages (sections 5 to 8) give a pose from fingertips, labels and the palm plane;
nothing in them asks whether the posed model explains the frame. This stage closes that loop
as model-based trackers of real hands do (articulated ICP with a silhouette term: Tagliasacchi
et al. 2015, Taylor et al. 2016): all degrees of freedom at once (6 global, the 15 free finger
angles, the 2 wrist angles) minimize, by Levenberg-Marquardt under the joint limits,

    E = w_d  sum_i rho(n_i . (p_i - q_i))^2        data to model: the hand's points p_i to
                                                    their nearest skin point q_i (normal n_i)
      + w_s  sum_j |pi(x_j) - s_j|^2 (d_j / f)^2    model to data: skin samples x_j whose pixel
                                                    lies off the hand go to the nearest hand
                                                    pixel s_j
      + w_z  sum_j max(0, d_obs - m - d_j)^2        free space: no skin in front of the seen
                                                    surface by more than m
      + w_t  sum_f |tip_f - t_f|^2                  the detected fingertips t_f (section 7)
      + |W (theta - theta_ref)|^2                   the temporal prior

with correspondences found again at each iteration (ICP). The Jacobians are analytic: every
skin point moves rigidly with its bone, and each parameter turns the bones below its joint
about the joint's axis, so d x / d theta = w x x + v for a twist (w, v) per bone and parameter.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .camera import Intrinsics, project
from .config import RefineConfig
from .fit import HandPoints, SkinDistance
from .kernels import add_joint_twists, jacobian_rows, silhouette_rows
from .model import (ANGLE_INDEX, FINGERS, FOREARM_BONE, LABELS, N_BONES, WRIST_ANGLES,
                    HandModel, Kinematics, Pose, euler_to_matrix, matrix_to_euler)
from .chains import FingerChains
from .finger_search import FingerSearch

#: parameter layout: translation (3), rotation increment (3), free finger angles (5 x 3:
#: flex0, abd0, flex1), wrist (flex, dev)
N_PARAMS = 6 + 15 + 2
_FINGER_PARAMS = slice(6, 21)
_WRIST_PARAMS = slice(21, 23)


def _rodrigues(w: np.ndarray) -> np.ndarray:
    return cv2.Rodrigues(np.asarray(w, np.float64).reshape(3, 1))[0]


@dataclass
class FrameData:
    """What the refinement needs of one frame, computed once for every start tried on it."""

    points: np.ndarray          # (N, 3) the hand's points (subsampled)
    dense: np.ndarray           # (M, 3) more of them, for the per-finger search
    mask: np.ndarray            # (H, W) bool, the hand's pixels
    depth_mm: np.ndarray        # (H, W) float32, the hand's readings (0 elsewhere)
    K: Intrinsics
    box: np.ndarray             # (4,) int: u0, v0, u1, v1, the window of the nearest-pixel labels
    labels: np.ndarray          # (v1 - v0, u1 - u0) the distance transform's nearest-pixel label
    table: np.ndarray           # (L, 2) (u, v) of each label's hand pixel

    #: the nearest-pixel labels are computed in the hand's box grown by this (px); a sample
    #: farther out is first brought to the box's edge
    margin_px = 24
    #: the hand's points the per-finger search weighs (PoseRefiner.finger_search)
    dense_points = 2000

    @classmethod
    def build(cls, hand: HandPoints, K: Intrinsics, max_points: int, slack_px: int = 0,
              seed: int = 0) -> "FrameData":
        """From the hand's points (``max_points`` of them drawn, seeded); the silhouette is the
        hand's pixels dilated by ``slack_px``."""
        def even(n):                   # evenly over the image, from a seeded offset
            pts = hand.points
            if len(pts) <= n:
                return pts
            stride = len(pts) / n
            start = np.random.default_rng(seed).random() * stride
            return pts[(start + stride * np.arange(n)).astype(int)]

        pts = even(max_points)
        mask = hand.mask
        if slack_px > 0:    # sensors lose the silhouette's edge pixels: the skin may lie there
            mask = cv2.dilate(mask.astype(np.uint8), np.ones((2 * slack_px + 1,) * 2, np.uint8)) > 0
        # the nearest hand pixel of every pixel near the hand: the distance transform's label
        # of the nearest zero (hand) pixel, and a table of the labelled pixels' coordinates
        H, W = mask.shape
        v, u = hand.pixels.T
        m = cls.margin_px
        box = np.array([max(0, u.min() - m), max(0, v.min() - m), min(W, u.max() + m + 1),
                        min(H, v.max() + m + 1)], np.int64)
        u0, v0, u1, v1 = box
        sub = mask[v0:v1, u0:u1]
        _, lab = cv2.distanceTransformWithLabels((~sub).astype(np.uint8), cv2.DIST_L2, 3,
                                                 labelType=cv2.DIST_LABEL_PIXEL)
        sv, su = np.nonzero(sub)
        table = np.zeros((lab.max() + 1, 2), np.int32)
        table[lab[sv, su]] = np.stack([su + u0, sv + v0], 1)
        return cls(points=pts, dense=even(cls.dense_points), mask=mask, depth_mm=hand.depth_mm, K=K,
                   box=box, labels=lab, table=table)

    def nearest(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The nearest hand pixel (N, 2) (u, v) of pixels (u, v) (ints)."""
        u0, v0, u1, v1 = self.box
        return self.table[self.labels[np.clip(v, v0, v1 - 1) - v0, np.clip(u, u0, u1 - 1) - u0]]


def image_offsets(x: np.ndarray, targets: np.ndarray, K: Intrinsics) -> np.ndarray:
    """The image offsets (N, 2) of points ``x`` (N, 3) from ``targets`` (N, 3), in metres at
    the depth of ``x``: (du d / fx, dv d / fy), d = -z."""
    return (project(x, K) - project(targets, K)) * (-x[:, 2:3] / np.array([K.fx, K.fy]))


@dataclass
class RefineResult:
    pose: Pose
    energy: float               # the final E (m^2, weighted)
    data_mm: float              # mean data-to-model distance, each capped at RefineConfig.data_cap_m
    off_share: float            # share of the skin samples off the hand or in front of it
    distances: np.ndarray       # (N,) distance of each of the frame's points to the skin (m)
    iterations: int


class PoseRefiner:
    """Levenberg-Marquardt refinement of a whole pose against one frame (module doc).

    Parameters
    ----------
    model : HandModel
    config : RefineConfig
    skin : SkinDistance, optional
        The distances to the model's skin (shared with the fit measure; built if not given).
    """

    def __init__(self, model: HandModel, config: RefineConfig = RefineConfig(),
                 skin: SkinDistance | None = None):
        self.model = model
        self.cfg = config
        self.chains = FingerChains(model)
        self.skin = skin or SkinDistance(model)
        self._sign = -1.0 if model.mirrored else 1.0
        self._M = np.diag([-1.0, 1.0, 1.0]) if model.mirrored else np.eye(3)
        self._wrist_idx = np.array([ANGLE_INDEX[n] for n in WRIST_ANGLES])
        t = model.table
        self._wrist_lo = np.radians(t.lower_deg[self._wrist_idx])
        self._wrist_hi = np.radians(t.upper_deg[self._wrist_idx])
        self._samples = self._skin_samples(config.silhouette_samples)
        self._joint_table()
        self._search = FingerSearch(model, config, self.skin, self.chains)
        m = config.max_step
        self._max_step = np.concatenate([np.full(3, m[0]), np.full(3, m[1]), np.full(15, m[2]),
                                         np.full(2, m[3])])

    # ---- model samples for the silhouette and free-space terms
    def _skin_samples(self, per_cm2: float) -> tuple[np.ndarray, np.ndarray]:
        """Points on the palm, finger and (near the wrist) forearm skin, in their bones'
        frames, and their bones: about ``per_cm2`` points per cm^2, at least 6 a piece."""
        import trimesh

        P, B = [], []
        wrist_y = self.model.wrist[1]
        for pc in self.model.pieces:
            n = max(6, int(round(pc.mesh.area * 1e4 * per_cm2)))
            x = np.asarray(trimesh.sample.sample_surface(pc.mesh, n, seed=0)[0])
            if pc.label == LABELS["forearm"]:
                # only the wrist end: the data keep only a hand's reach of the forearm
                x = x[x[:, 1] > wrist_y - self.cfg.forearm_reach_m]
            P.append(x)
            B.append(np.full(len(x), pc.bone))
        return np.vstack(P), np.concatenate(B)

    # ---- kinematics and twists
    def twists(self, pose: Pose, kin: Kinematics) -> tuple[np.ndarray, np.ndarray]:
        """(W, V), each (N_BONES, N_PARAMS, 3): a point x on bone b moves by
        d x / d theta_j = W[b, j] x x + V[b, j] (camera frame)."""
        W = np.zeros((N_BONES, N_PARAMS, 3))
        V = np.zeros((N_BONES, N_PARAMS, 3))
        eye = np.eye(3)
        V[:, 0:3] = eye                                               # translation
        W[:, 3:6] = eye                                               # turn about the palm centre
        cx, cy, cz = pose.palm_center
        V[:, 3:6] = [[0.0, cz, -cy], [-cz, 0.0, cx], [cy, -cx, 0.0]]  # -e_k x c, written out
        ch, s, J, B = self.chains, self._sign, kin.joints, kin.bones
        RGM = euler_to_matrix(*pose.rotation) @ self._M
        # one row per (joint axis, parameter): axis, pivot, coupling factor; the bones it
        # turns are the joint's own and those below it (self._joint_bones)
        b0 = 1 + 3 * np.arange(5)
        jt = J[1:].reshape(5, 4, 3)[:, :3]                            # the chains' 3 joints
        f = pose.angles[self._wrist_idx[0]]
        # flexion turns about the bone's x; abduction about minus its parent frame's z (the
        # base frame's for the first joint); a mirrored hand turns the other way about the
        # mirrored axis; the forearm by Rx(-flex) Rz(dev) about the wrist joint
        axes = np.concatenate([
            B[b0, :3, 0], -s * (RGM @ ch.base_R[:, :, 2].T).T, -s * B[b0, :3, 2],
            B[b0 + 1, :3, 0], B[b0 + 2, :3, 0],
            s * (RGM @ np.array([[-1.0, 0.0, 0.0], [0.0, np.sin(f), np.cos(f)]]).T).T])
        pivots = np.concatenate([jt[:, 0], jt[:, 0], jt[:, 1], jt[:, 1], jt[:, 2], J[[0, 0]]])
        add_joint_twists(W, V, self._joint_bones, self._joint_params, self._joint_rows,
                         np.ascontiguousarray(axes), np.ascontiguousarray(pivots), self._joint_coef)
        return W, V

    def _joint_table(self) -> None:
        """The fixed structure of :meth:`twists`: for each of its 27 axis rows (5 flex0, 5 abd0,
        5 coupled MCP abductions, 5 flex1, 5 coupled DIP flexions, 2 wrist) its coupling
        factor, and the (bone, parameter) pairs it moves."""
        ch = self.chains
        coef = np.concatenate([np.ones(10), ch.c_abd1, np.ones(5), ch.c_flex2, np.ones(2)])
        rows, bones, params = [], [], []
        for i in range(5):
            b0, j0 = 1 + 3 * i, 6 + 3 * i
            for row, first, j in ((i, 0, j0), (5 + i, 0, j0 + 1), (10 + i, 1, j0 + 1),
                                  (15 + i, 1, j0 + 2), (20 + i, 2, j0 + 2)):
                for b in range(b0 + first, b0 + 3):
                    rows.append(row)
                    bones.append(b)
                    params.append(j)
        for k in range(2):
            rows.append(25 + k)
            bones.append(FOREARM_BONE)
            params.append(21 + k)
        self._joint_coef = coef
        self._joint_rows, self._joint_bones, self._joint_params = map(np.array, (rows, bones, params))

    @staticmethod
    def _rows(W, V, bones, x, a):
        """Jacobian rows (N, N_PARAMS) of a . x for points ``x`` (N, 3) on ``bones`` (N,) and
        fixed directions ``a`` (N, 3): a . (w x x + v) = w . (x x a) + v . a
        (tracker.kernels.jacobian_rows; no BLAS product: its threads would spin on the core
        the renderer needs)."""
        return jacobian_rows(W, V, bones, x, a)

    @staticmethod
    def _stack(blocks) -> tuple:
        """The blocks' bones, points, directions and residuals, each concatenated."""
        return tuple(np.concatenate(part) for part in zip(*blocks))

    # ---- parameters
    def _step(self, pose: Pose, delta: np.ndarray) -> Pose:
        """The pose moved by ``delta`` (N_PARAMS,), kept inside the limits."""
        out = pose.copy()
        out.palm_center = pose.palm_center + delta[:3]
        R = _rodrigues(delta[3:6]) @ euler_to_matrix(*pose.rotation)
        out.rotation = matrix_to_euler(R)
        ch = self.chains
        free = np.clip(ch.free_of(pose.angles) + delta[_FINGER_PARAMS].reshape(5, 3), ch.lo, ch.hi)
        out.angles = ch.angles_of(free, pose.angles)
        out.angles[self._wrist_idx] = np.clip(pose.angles[self._wrist_idx] + delta[_WRIST_PARAMS],
                                              self._wrist_lo, self._wrist_hi)
        return out

    def _prior(self, pose: Pose, ref: Pose) -> np.ndarray:
        """theta - theta_ref in the parameter layout (rotation as a camera-frame vector)."""
        d = np.zeros(N_PARAMS)
        d[:3] = pose.palm_center - ref.palm_center
        dR = euler_to_matrix(*pose.rotation) @ euler_to_matrix(*ref.rotation).T
        d[3:6] = cv2.Rodrigues(dR)[0].ravel()
        ch = self.chains
        d[_FINGER_PARAMS] = (ch.free_of(pose.angles) - ch.free_of(ref.angles)).ravel()
        d[_WRIST_PARAMS] = pose.angles[self._wrist_idx] - ref.angles[self._wrist_idx]
        return d

    def _prior_weights(self) -> np.ndarray:
        c = self.cfg
        return np.concatenate([np.full(3, c.prior_translation), np.full(3, c.prior_rotation),
                               np.full(15, c.prior_finger), np.full(2, c.prior_wrist)])

    # ---- the energy's terms, linearized
    def _blocks(self, pose: Pose, kin: Kinematics, frame: FrameData, tips: dict | None,
                image_tips: dict | None = None):
        """The energy's residuals as blocks (bones, points x, directions a, residuals): each
        residual changes as a . dx of its skin point x on its bone (weights folded into a and
        the residual); and the mean capped data distance and the share of skin off the hand."""
        cfg, K = self.cfg, frame.K
        blocks = []
        # data to model: each point to its nearest piece of skin, point to plane
        p = frame.points
        resid, nrm, bone = self.skin.nearest(p, kin)
        q = p - resid[:, None] * nrm                                  # the nearest skin point
        # robust weights (Cauchy): points no piece explains (sensor noise, another object)
        # lose their pull
        w_rob = 1.0 / (1.0 + (resid / cfg.data_sigma_m) ** 2)
        w = np.sqrt(cfg.data_weight / len(p) * w_rob)
        blocks.append((bone, q, -nrm * w[:, None], resid * w))
        # the mean capped distance: unlike the median, fingers the model leaves out count
        e_data = float(np.mean(np.minimum(np.abs(resid), cfg.data_cap_m)))
        # model to data: skin samples off the hand's silhouette (toward the nearest hand
        # pixel, in metres at their depth), and in front of its surface (free space)
        S, Sb = self._samples
        n_s = len(S)
        *rows, n_off, n_front = silhouette_rows(
            kin.bones[:, :3, :3], kin.bones[:, :3, 3], S, Sb, K.fx, K.fy, K.cx, K.cy, K.width,
            K.height, frame.mask, frame.depth_mm, frame.box, frame.labels, frame.table,
            np.sqrt(cfg.silhouette_weight / n_s), np.sqrt(cfg.free_space_weight / n_s),
            cfg.free_space_margin_m)
        blocks.append(tuple(rows))
        off_share = float((n_off + n_front) / n_s)
        # the detected fingertips
        if tips:
            wt = np.sqrt(cfg.tip_weight)
            for i, f in enumerate(FINGERS):
                if tips.get(f) is not None:
                    tip = kin.fingertips[i]
                    blocks.append((np.full(3, 3 + 3 * i), np.tile(tip, (3, 1)), np.eye(3) * wt,
                                   (tip - np.asarray(tips[f])) * wt))
        if image_tips:
            blocks += self._image_tip_blocks(kin, image_tips, K)
        return blocks, (e_data, off_share, np.abs(resid))

    def _image_tip_blocks(self, kin: Kinematics, tips: dict, K: Intrinsics) -> list:
        """The model's fingertips held to detected ones in the image: each tip's pixel offset,
        in metres at the model tip's depth, beyond ``tracked_tip_slack_m`` (a dead zone: the
        visible tip lies a little off the model's), one residual along the offset. Unlike the
        3D pull, the tip's reading, often noisy at the silhouette's end, does not count."""
        cfg = self.cfg
        idx = np.array([i for i, f in enumerate(FINGERS) if tips.get(f) is not None], int)
        if not len(idx):
            return []
        x = kin.fingertips[idx]                                       # (M, 3)
        d = -x[:, 2]
        e = image_offsets(x, np.array([tips[FINGERS[i]] for i in idx], float), K)
        n = np.hypot(e[:, 0], e[:, 1])
        slack = cfg.tracked_tip_slack_m + cfg.tracked_tip_slack_px * d / K.fx
        far = n > slack
        if not far.any():
            return []
        x, d, u, n, slack = x[far], d[far], e[far] / n[far, None], n[far], slack[far]
        wt = np.sqrt(cfg.tracked_tip_weight)
        # one residual along the offset e = (du d / fx, dv d / fy), d = -z: d e = (dx, -dy) +
        # ((x, -y) - e) dz / d, d |e| = u . d e, and the slack's pixels grow with d
        a = np.stack([u[:, 0], -u[:, 1], (u[:, 0] * x[:, 0] - u[:, 1] * x[:, 1] - n) / d +
                      cfg.tracked_tip_slack_px / K.fx], 1) * wt
        return [(3 + 3 * idx[far], x, a, (n - slack) * wt)]

    def _linearize(self, pose: Pose, frame: FrameData, tips: dict | None, jacobian: bool = True,
                   image_tips: dict | None = None):
        """Residuals r and Jacobian J (r + J delta ~ r(theta + delta); None unless
        ``jacobian``), weights folded in, and the energy's parts for the result: the mean
        capped data distance, the share of skin off the hand, each point's distance."""
        kin = self.model.forward(pose)
        blocks, stats = self._blocks(pose, kin, frame, tips, image_tips)
        b, x, a, r = self._stack(blocks)
        J = self._rows(*self.twists(pose, kin), b, x, a) if jacobian else None
        return r, J, stats

    # ---- the hand's shape (tracker.shape)
    def _shape_rows(self, pose: Pose, kin: Kinematics, bones, x, a, build: bool = True) -> np.ndarray:
        """Jacobian rows (N, 8) of a . x with respect to relative changes (d s / s, d k / k,
        d t / t, d w / w) of the hand's scale, the five finger length factors, the fingers'
        thickness and the palm's width (HandShape): the hand grows about the palm centre c,
        s d x / d s = x - c; a finger grows along its chain, k d x / d k = x' - base with x' the
        point's foot on its phalanx axis, and thickens away from that axis, t d x / d t = x - x';
        the palm widens along the hand frame's x axis e, w d x / d w = ((x - c) . e) e, and a
        finger moves across with its base, ((base - c) . e) e. Without ``build``, the first 6
        columns alone."""
        out = np.zeros((len(x), 8 if build else 6))
        c = pose.palm_center
        out[:, 0] = np.einsum("nk,nk->n", a, x - c)
        if build:
            e = kin.bones[0, :3, 0]                  # the hand frame's x (a left hand's mirrored)
            ae = a @ e
            palm = bones == 0
            out[palm, 7] = ae[palm] * ((x[palm] - c) @ e)
        fing = (bones >= 1) & (bones < FOREARM_BONE)
        if fing.any():
            b = bones[fing]
            i = (b - 1) // 3
            B = kin.bones[b]
            axis, org = B[:, :3, 1], B[:, :3, 3]
            foot = org + np.einsum("nk,nk->n", x[fing] - org, axis)[:, None] * axis
            base = kin.joints[1 + 4 * i]
            rows = np.flatnonzero(fing)
            out[rows, 1 + i] = np.einsum("nk,nk->n", a[fing], foot - base)
            if build:
                out[rows, 6] = np.einsum("nk,nk->n", a[fing], x[fing] - foot)
                out[rows, 7] = ae[fing] * ((base - c) @ e)
        return out

    def shape_system(self, pose: Pose, frame: FrameData, build: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """The frame's normal equations (H (8, 8), g (8,)) for a relative change of the hand's
        shape (scale, finger factors, thickness, palm width), the pose marginalized out (its
        prior kept): the change that would best explain this frame is -H^-1 g (tracker.shape
        sums them). Without ``build``, H (6, 6) and g (6,) of the size alone."""
        kin = self.model.forward(pose)
        W, V = self.twists(pose, kin)
        b, x, a, r = self._stack(self._blocks(pose, kin, frame, None)[0])
        Jp = self._rows(W, V, b, x, a)
        Js = self._shape_rows(pose, kin, b, x, a, build)
        App = Jp.T @ Jp + np.diag(self._prior_weights())
        X = np.linalg.solve(App, np.hstack([Jp.T @ Js, (Jp.T @ r)[:, None]]))
        n = Js.shape[1]
        H = Js.T @ Js - (Js.T @ Jp) @ X[:, :n]
        g = Js.T @ r - (Js.T @ Jp) @ X[:, n]
        return H, g

    # ---- each finger on a coarse grid (starts)
    def finger_search(self, pose: Pose, frame: FrameData, held: list[str] | tuple = (),
                      last: Pose | None = None, tips: dict | None = None) -> Pose:
        """Each finger tried at the flexions of a coarse grid, the others held, and set to the
        one that explains the frame best; the fingers named in ``held`` are left as they are,
        those of ``last`` are tried too, those with ``tips`` kept near them
        (tracker.finger_search)."""
        return self._search(pose, frame, held, last, tips)

    # ---- the solver
    def score(self, res: RefineResult, tips: dict | None = None) -> float:
        """How badly a refined pose explains the frame, to choose among starts (lower is
        better): the mean capped data-to-model distance, the share of skin off the hand, and
        the model's distance to given fingertips {finger: (3,)}, each against its scale
        (RefineConfig.score_scales)."""
        a, b, c = self.cfg.score_scales
        out = res.data_mm * 1e-3 / a + res.off_share / b
        if tips:
            kin = self.model.forward(res.pose)
            e = [min(np.linalg.norm(kin.fingertips[i] - tips[f]), 3 * c)
                 for i, f in enumerate(FINGERS) if tips.get(f) is not None]
            out += float(np.mean(e)) / c if e else 0.0
        return out

    def refine(self, pose: Pose, frame: FrameData, ref: Pose | None = None,
               tips: dict | None = None, iterations: int | None = None,
               image_tips: dict | None = None) -> RefineResult:
        """Levenberg-Marquardt from ``pose`` toward the minimum of E (module doc).

        ``ref`` is the prior's pose (default: the start), ``tips`` the detected fingertips
        {finger: (3,) | None} to hold the model's tips to (RefineConfig.tip_weight);
        ``image_tips`` the same, held in the image only (their pixels;
        RefineConfig.tracked_tip_*).
        """
        cfg = self.cfg
        ref = pose if ref is None else ref
        wp = np.sqrt(self._prior_weights())
        lam = cfg.damping
        cur = pose
        n_it = iterations if iterations is not None else cfg.iterations
        r, J, stats = self._linearize(cur, frame, tips, jacobian=n_it > 0, image_tips=image_tips)
        pr = self._prior(cur, ref) * wp
        energy = float(r @ r + pr @ pr)
        best = (energy, cur, stats)
        for it in range(n_it):
            A = J.T @ J + np.diag(wp ** 2)
            g = J.T @ r + wp * pr
            delta = -np.linalg.solve(A + lam * np.diag(np.diag(A) + 1e-12), g)
            # a trust region: directions the frame hardly constrains (a finger with few points
            # on it) must not take a wild first step
            delta *= min(1.0, 1.0 / np.max(np.abs(delta) / self._max_step))
            # every step is taken, as ICP does: the energy jumps where correspondences change
            # (the nearest piece of skin, a sample's pixel), so a step that raises it can still
            # lead on; the damping follows, and the best pose seen is the answer
            cur = self._step(cur, delta)
            last = it == n_it - 1 or np.abs(delta).max() < cfg.converged
            r, J, stats = self._linearize(cur, frame, tips, jacobian=not last, image_tips=image_tips)
            pr = self._prior(cur, ref) * wp
            en = float(r @ r + pr @ pr)
            lam = max(lam * 0.3, 1e-6) if en < energy else lam * 4.0
            energy = en
            if en < best[0]:
                best = (en, cur, stats)
            if last:
                break
        energy, cur, (e_data, off, dist) = best
        return RefineResult(pose=cur, energy=energy, data_mm=e_data * 1e3, off_share=off,
                            distances=dist, iterations=it + 1 if n_it else 0)
