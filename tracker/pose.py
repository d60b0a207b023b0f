"""Hand pose estimation (paper section 8): global rotation from the palm, per-finger CCD IK.

Global rotation (section 8.1): the palm normal v_n is the smallest-eigenvalue eigenvector of the
palm points; the image vector from the palm centre to the centroid of the middle-finger part
approximates the projection of v_t, which gives rz (eq. 8 under the limits of eq. 1); rx and ry
then follow in closed form from v_n = R_g (0, 0, 1), clipped to eq. (1).

Local pose (section 8.2): each finger is a chain with 3 free angles (the coupling of the assets
table sets the rest); eq. (9) is solved by cyclic coordinate descent, one free angle at a time,
each step a 1D search over multi-scale offsets inside the angle's static limits. The five fingers are solved at once
(the same chain structure, batched in numpy).

Beyond the paper (``mode="ours"``): the palm plane is a RANSAC plane of the palm points with
nothing behind it (curled fingers labelled palm lie in front of it); rz comes from the forearm;
the model palm and wrist are then fitted to the plane's points by point-to-plane ICP (rx, ry
and the palm centre). The chain is also fitted to the 3D points the parser labelled as that
finger (distance to the model's phalanx axes minus their radii), so a curled finger, whose tip
is hidden, still gets its flexion from what is seen of it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scipy.spatial import cKDTree

from .camera import Intrinsics, project
from .config import PoseConfig
from .chains import FingerChains, ChainSegments
from .model import FINGER_LABEL, FINGERS, FOREARM_BONE, LABELS, HandModel, Pose, euler_to_matrix
from .palm import forearm_axis, palm_normal, palm_plane_inliers, rotation_from_vectors

MODES = ("paper", "ours")


# --------------------------------------------------------------------------- the model's surface

def _surface_samples(model: HandModel, pieces: tuple[str, ...], spacing_m: float):
    """Points about ``spacing_m`` apart (uniform by area, seeded) on the named pieces of the
    hand frame (the palm, and the forearm at zero wrist angles; mirrored for a left hand like
    the skin), their outward normals, and whether each is on the forearm."""
    import trimesh

    P, N, F = [], [], []
    for pc in model.pieces:
        if pc.name not in pieces:
            continue
        count = int(np.ceil(pc.mesh.area / spacing_m ** 2))
        x, face = trimesh.sample.sample_surface(pc.mesh, count, seed=0)
        P.append(np.asarray(x))
        N.append(pc.mesh.face_normals[face])
        F.append(np.full(len(x), pc.label == LABELS["forearm"]))
    return np.vstack(P), np.vstack(N), np.concatenate(F)


# --------------------------------------------------------------------------- the estimator

@dataclass
class PoseResult:
    pose: Pose
    normal: np.ndarray | None            # v_n (camera frame), None when the palm was too small
    direction_uv: np.ndarray | None      # v_t^- in the image
    fitted: dict                         # finger -> "tip" | "points" | "predicted"
    targets: dict | None = None          # finger -> the 3D target its tip was fitted to, or None


class PoseEstimator:
    """Global rotation and local pose of one frame (paper section 8).

    Parameters
    ----------
    intrinsics : Intrinsics
    model : HandModel
    config : PoseConfig
    """

    def __init__(self, intrinsics: Intrinsics, model: HandModel, config: PoseConfig = PoseConfig()):
        self.K = intrinsics
        self.model = model
        self.cfg = config
        self.chains = FingerChains(model)
        S, SN, forearm = _surface_samples(model, ("palm", "forearm"), config.palm_icp_spacing_m)
        keep = ~forearm | (S[:, 1] > model.wrist[1] - config.palm_icp_wrist_m)   # palm and wrist
        # the back of the hand never faces the camera within eq. (1): only the palm side and
        # the rims are kept (a start in front of the palm would pair points with the back)
        keep &= SN[:, 2] > -0.2
        self._palm_surface = (S[keep], SN[keep], cKDTree(S[keep]))
        self._mirror = np.array([-1.0, 1.0, 1.0]) if model.mirrored else np.ones(3)
        # eq. (1) for rx and ry, or the config's wider tilt (real palms tilt further); rz over
        # the range the config allows (real hands point anywhere)
        self.limits_deg = np.array(model.table.global_limits_deg, float)
        if config.tilt_range_deg is not None:
            self.limits_deg[:2] = config.tilt_range_deg
        self.limits_deg[2] = config.rz_range_deg
        self._axis_of = None                    # (detection, its forearm_axis)

    # ---- section 8.1
    def global_rotation(self, palm_points: np.ndarray, palm_px: np.ndarray,
                        middle_px: np.ndarray | None, fallback: np.ndarray) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """(rx, ry, rz) from the palm points and the middle-finger centroid (pixels (u, v)).

        ``fallback`` (rad) is used for what cannot be measured: all of it without enough palm
        points, rz without a middle finger in view.
        """
        lim = self.limits_deg
        if len(palm_points) < self.cfg.min_palm_points:
            return np.array(fallback, float), None, None
        n = palm_normal(palm_points)
        if middle_px is None:
            rz = fallback[2]
            d = np.array([-np.sin(rz), -np.cos(rz)])      # the image vector that gives rz back
        else:
            d = np.asarray(middle_px, float) - np.asarray(palm_px, float)
        return rotation_from_vectors(n, d, lim), n, d

    # ---- section 8.2
    def solve_fingers(self, pose: Pose, targets: dict[str, np.ndarray | None],
                      finger_points: dict[str, np.ndarray] | None = None,
                      prior: np.ndarray | None = None,
                      depth_mm: np.ndarray | None = None) -> tuple[np.ndarray, dict]:
        """CCD of eq. (9) for the five chains at the global pose of ``pose``.

        With ``depth_mm`` (the frame, mode "ours"), a model finger that would lie in front of
        what the camera sees (over background, or nearer than the observed surface) pays a
        free-space penalty: an observed curled finger then cannot be fitted stretched.

        ``targets`` are detected fingertips (camera frame); ``finger_points`` the points labelled
        as each finger (used by mode "ours"); ``prior`` the free angles (5, 3) predicted for this
        frame, the start of the descent and the answer for a finger with nothing to fit.
        Returns the 21 angles and, per finger, what it was fitted to.
        """
        cfg, ch = self.cfg, self.chains
        R = euler_to_matrix(*pose.rotation)
        to_hand = lambda p: ((np.asarray(p) - pose.palm_center) @ R) * self._mirror  # noqa: E731
        free = ch.free_of(pose.angles) if prior is None else np.array(prior, float)
        free = np.clip(free, ch.lo, ch.hi)
        tgt = np.zeros((5, 3))
        has_tip = np.zeros(5, bool)
        for i, f in enumerate(FINGERS):
            if targets.get(f) is not None:
                tgt[i] = to_hand(targets[f])
                has_tip[i] = True
        pts = None
        n_pts = np.zeros(5, int)
        if finger_points is not None and cfg.points_weight > 0:
            m = cfg.max_finger_points
            pts = np.zeros((5, m, 3))
            for i, f in enumerate(FINGERS):
                p = finger_points.get(f)
                if p is None or len(p) < cfg.min_finger_points:
                    continue
                if len(p) > m:
                    p = p[np.linspace(0, len(p) - 1, m).astype(int)]
                pts[i, :len(p)] = to_hand(p)
                n_pts[i] = len(p)
        use_pts = n_pts > 0
        w_pts = np.where(n_pts > 0, cfg.points_weight / np.maximum(n_pts, 1), 0.0)
        valid = np.arange(pts.shape[1])[None, :] < n_pts[:, None] if pts is not None else None
        w_prior = cfg.prior_weight
        Rc = R * self._mirror[None, :]                       # hand frame -> camera (mirrored)
        K = self.K
        seg_t = np.asarray(cfg.free_space_samples, float)   # positions along segments 2 and 3
        # everything in each finger's base frame (its MCP at the origin), where the chains are
        # computed: targets, points, and the map of the free-space samples to the camera
        bR, bp = ch.base_R, ch.base_p
        tgt_b = np.moveaxis(np.einsum("fji,fj->fi", bR, tgt - bp), -1, 0)[..., None]   # (3, 5, 1)
        if pts is not None:
            pts_b = np.einsum("fji,fnj->ifn", bR, pts - bp[:, None])[:, :, None, None]  # (3, 5, 1, 1, N)
            w_valid = np.where(valid, w_pts[:, None], 0.0)[:, :, None]               # (5, N, 1)
            segments = ChainSegments(ch.radii, ch.lengths)
        to_cam = Rc @ bR                                     # (5, 3, 3), times columns
        cam_0 = (bp @ Rc.T + pose.palm_center)[:, :, None]   # (5, 3, 1)
        if depth_mm is not None:
            H, W = depth_mm.shape
            depth_flat = depth_mm.ravel()

        def free_space(J: np.ndarray) -> np.ndarray:        # local joints (3, 5, B, 3) -> (5, B)
            B = J.shape[2]
            a = J[..., :2, None]                             # segments 2 and 3 (PIP.., DIP..)
            S = (a + (J[..., 1:, None] - a) * seg_t).reshape(3, 5, -1)
            P = to_cam @ S.transpose(1, 0, 2) + cam_0        # (5, 3, B * 4)
            d = -P[:, 2]
            u = np.round(K.cx + K.fx * P[:, 0] / d).astype(int)
            v = np.round(K.cy - K.fy * P[:, 1] / d).astype(int)
            inside = (u >= 0) & (u < W) & (v >= 0) & (v < H)
            d_obs = np.where(inside, depth_flat.take(np.clip(v, 0, H - 1) * W + np.clip(u, 0, W - 1)), 0.0)
            # in front of the observed surface by more than the margin (or over a far
            # background); no reading is not evidence (dropouts)
            gap = np.where(d_obs > 0, d_obs - d * 1e3 - cfg.free_space_margin_mm, 0.0)
            bad = np.clip(gap / cfg.free_space_margin_mm, 0.0, 1.0)
            return bad.reshape(5, B, -1).mean(-1)

        def cost(cand: np.ndarray, tip: np.ndarray = has_tip) -> np.ndarray:   # (5, B, 3) -> (5, B)
            J = ch.local_joints(cand)
            e = J[..., 2] - tgt_b
            c = np.where(tip[:, None], (e * e).sum(0), 0.0)                      # eq. (9)
            if pts is not None and use_pts.any():
                d = segments.distance(pts_b, 0.0, J)
                d = np.minimum(d, cfg.point_truncation_m)
                c = c + (d * d @ w_valid)[..., 0]
            if depth_mm is not None and cfg.free_space_weight > 0 and not tip.all():
                # only for chains fitted without a tip: a believed tip already places the
                # finger, and the term would only add the silhouette's noise to it
                c = c + np.where(tip, 0.0, cfg.free_space_weight)[:, None] * free_space(J)
            dc = cand - free0[:, None]
            return c + w_prior * (dc * dc).sum(-1)

        steps = np.radians(np.asarray(cfg.ccd_steps_deg, float))
        steps = np.concatenate([-steps[::-1], [0.0], steps])

        def descend(free: np.ndarray, tip: np.ndarray) -> np.ndarray:
            free = free.copy()
            if tip.any():
                # start each chain with a tip from the closed-form reach, when it fits better
                start = np.where(tip[:, None], ch.reach(tgt), free)
                both = np.stack([free, start], 1)
                free = both[np.arange(5), np.argmin(cost(both, tip), 1)]
            go = tip | use_pts
            for _ in range(cfg.ccd_sweeps):
                for j in (2, 1, 0):                          # distal to proximal, as CCD does
                    # exact-enough 1D minimization: multi-scale offsets around the current value
                    vals = np.clip(free[:, j, None] + steps[None], ch.lo[:, j, None], ch.hi[:, j, None])
                    cand = np.repeat(free[:, None], len(steps), 1)
                    cand[:, :, j] = vals
                    best = np.argmin(cost(cand, tip), 1)
                    free[:, j] = np.where(go, vals[np.arange(5), best], free[:, j])
            return free

        free0 = free.copy()
        free = descend(free0, has_tip)
        doubt = has_tip & use_pts
        if cfg.tip_doubt > 0 and depth_mm is not None and doubt.any():
            # beyond the paper: a curled finger's knuckle can pass for its tip. Fit the finger
            # without its tip too; when what is seen of the finger (its points, free space)
            # fits clearly better without it, the tip is not believed.
            none = np.zeros(5, bool)
            c_tip = cost(free[:, None], none)[:, 0]
            doubt &= c_tip > cfg.tip_doubt          # else no fit without the tip can beat it
            if doubt.any():
                alt = descend(free0, none)
                c_alt = cost(alt[:, None], none)[:, 0]
                drop = doubt & (c_tip > c_alt + cfg.tip_doubt)
                free = np.where(drop[:, None], alt, free)
                has_tip = has_tip & ~drop
        fitted = {f: ("tip" if has_tip[i] else "points" if use_pts[i] else "predicted")
                  for i, f in enumerate(FINGERS)}
        return ch.angles_of(free, pose.angles), fitted

    def estimate(self, det, labels: np.ndarray, tips: dict[str, np.ndarray | None],
                 previous: Pose, prior: np.ndarray | None = None, mode: str = "ours",
                 rotation_hint: np.ndarray | None = None,
                 depth_mm: np.ndarray | None = None,
                 rotation: np.ndarray | None = None, forearm_rz: bool = True) -> PoseResult:
        """The pose of one frame: T_g from detection, theta_g from the palm (8.1), IK (8.2).

        ``det`` is the :class:`~tracker.detect.Detection`, ``labels`` the parsing, ``tips`` the
        detected fingertips, ``previous`` the last pose (for what cannot be measured),
        ``rotation_hint`` the rotation used when no middle finger is seen (the parser's ICP),
        ``depth_mm`` the whole frame (for the free-space term of mode "ours"), ``rotation``
        a global rotation measured otherwise (an open hand's fingertips at a start), which
        then replaces section 8.1 and the palm fit (its rigid 3 cm of wrist turns a real hand
        whose wrist is bent). ``forearm_rz`` (mode "ours"): rz from the forearm's direction
        (False: from ``previous``, when a later stage fits the wrist's bend).
        """
        if mode not in MODES:
            raise ValueError(f"unknown pose mode {mode!r}; choose one of {', '.join(MODES)}")
        cfg = self.cfg
        v, u = det.pixels.T
        lab = labels[v, u]
        palm = lab == LABELS["palm"]
        mid = lab == FINGER_LABEL["middle"]
        middle_px = None
        if mid.sum() >= cfg.min_middle_pixels:
            middle_px = np.array([u[mid].mean(), v[mid].mean()])
        fallback = previous.rotation if rotation_hint is None else rotation_hint
        palm_points = det.points[palm]
        plane_points = palm_points
        if mode == "ours" and cfg.palm_ransac_m > 0 and len(palm_points) >= cfg.min_palm_points:
            keep = palm_plane_inliers(palm_points, cfg.palm_ransac_m, cfg.palm_ransac_hypotheses,
                                      cfg.palm_ransac_behind_weight, cfg.palm_ransac_score_points)
            if keep.sum() >= cfg.min_palm_points:
                plane_points = palm_points[keep]
        rot, n, d = self.global_rotation(plane_points, det.palm_px, middle_px, fallback)
        rz_forearm = None
        if rotation is not None:
            rot = np.asarray(rotation, float).copy()
        elif mode == "ours" and n is not None and det.forearm_dir is not None and forearm_rz:
            # beyond the paper: rz from the forearm's image direction, which a curled middle
            # finger does not disturb (the model's forearm is rigid with the palm). rz is
            # solved exactly: the model's forearm axis, projected, must take that direction.
            rz_forearm = self._rz_from_forearm(det, n, fallback[2], wrist=previous.angles)
            rot = rotation_from_vectors(n, np.array([-np.sin(rz_forearm), -np.cos(rz_forearm)]),
                                        self.limits_deg)
        # "ours": the palm ICP below starts from the last pose's palm centre (the detected one
        # sits on the fingers in front of a fist; the ICP moves it in the palm's plane too)
        start = previous.palm_center if mode == "ours" and n is not None else det.palm_center
        pose = Pose(start.copy(), rot, previous.angles.copy())
        points = None
        if mode == "ours" and n is not None and rotation is None:
            pose = self.refine_palm(pose, plane_points)
            if rz_forearm is not None:
                pose.rotation[2] = rz_forearm
        if mode == "ours":
            points = {f: det.points[lab == FINGER_LABEL[f]] for f in FINGERS}
            tips = self._tip_targets(tips, previous)
        angles, fitted = self.solve_fingers(pose, tips, points, prior,
                                            depth_mm=depth_mm if mode == "ours" else None)
        if any(v == "predicted" for v in fitted.values()):
            # a finger with nothing to fit (no tip; in "ours" not even labelled points) is
            # curled, its tip hidden: let it flex toward a curl rather than freeze
            ch = self.chains
            free = ch.free_of(angles)
            flexed = np.clip(np.radians(np.asarray(cfg.curled_free_deg)), ch.lo, ch.hi)
            for i, f in enumerate(FINGERS):
                if fitted[f] == "predicted":
                    free[i] += cfg.curl_rate * (flexed[i] - free[i])
            angles = ch.angles_of(free, angles)
        pose.angles = angles
        targets = {f: (tips.get(f) if fitted[f] == "tip" else None) for f in FINGERS}
        return PoseResult(pose=pose, normal=n, direction_uv=d, fitted=fitted, targets=targets)

    def _rz_from_forearm(self, det, normal: np.ndarray, rz: float, iterations: int = 3,
                         wrist: np.ndarray | None = None) -> float:
        """rz that turns the model's forearm axis, projected, onto the forearm's image
        direction; the forearm bent at the wrist as the angles ``wrist`` say (a pose's local
        angles; None: straight), so a bent wrist's forearm does not turn the palm."""
        lim = self.limits_deg
        axis = self._forearm_ends(wrist)
        du, dv = -self._forearm_axis(det)                            # forearm -> palm, in the image
        a_obs = np.arctan2(-du, -dv)
        for _ in range(iterations):
            R = euler_to_matrix(*rotation_from_vectors(normal, np.array([-np.sin(rz), -np.cos(rz)]), lim))
            pa, pb = project(axis @ R.T + det.palm_center, self.K)
            d = pa - pb
            rz = float(np.clip(np.angle(np.exp(1j * (rz + a_obs - np.arctan2(-d[0], -d[1])))),
                               *np.radians(lim[2])))
        return rz

    def _forearm_axis(self, det) -> np.ndarray:
        """forearm_axis(det), once a detection (the rz of the stages and the restart test
        both ask)."""
        if self._axis_of is None or self._axis_of[0] is not det:
            self._axis_of = (det, forearm_axis(det))
        return self._axis_of[1]

    def _forearm_ends(self, wrist: np.ndarray | None) -> np.ndarray:
        """The two ends (2, 3) of the model forearm's axis in the hand frame, bent at the wrist
        as the local angles ``wrist`` say (None: straight)."""
        fa = self.model.table.raw["forearm"]
        axis = np.array([fa["start"], fa["end"]], float) * self.model.shape.scale
        if wrist is not None:     # the forearm bone's transform in the hand frame
            B = self.model.forward(Pose(np.zeros(3), np.zeros(3), wrist)).bones[FOREARM_BONE]
            axis = (axis * self._mirror) @ B[:3, :3].T + B[:3, 3]
        return axis

    def forearm_turn(self, det, pose: Pose, min_share: float = 0.35, both: bool = False) -> float | None:
        """The angle (rad, wrapped to +-pi) from the image direction of ``pose``'s model forearm
        (tilted, and bent at the wrist, as the pose says) to the detected forearm's.

        None without a detected forearm, or when the model's forearm is seen so nearly
        end-on that its image is under ``min_share`` of its length (its direction is then
        noise). The image angle of the forearm is not rz: a palm tilted by 40 deg turns it by
        50 to 65 deg from rz, which a comparison with rz takes for a cut in the video.

        ``both``: the smaller of the turns to the two detected directions, the forearm pixels'
        principal axis (:func:`forearm_axis`) and the detector's palm-to-forearm direction. A
        turn of the hand turns both. Where the forearm's pixels are few or not a clean strip
        the two disagree (frame 2 of sr305-open-hand, a short stub of forearm: by 62 deg), and
        the restart test, with the axis alone, took a start whose model forearm lay between
        them for a cut on 21 of the next 29 frames of that hand held still.
        """
        if det.forearm_dir is None:
            return None
        ends = self._forearm_ends(pose.angles) @ euler_to_matrix(*pose.rotation).T + pose.palm_center
        pa, pb = project(ends, self.K)
        d = pa - pb                                            # forearm -> palm, in the image
        depth = -ends[:, 2].mean()
        if depth <= 0 or np.linalg.norm(d) < min_share * self.K.fx * np.linalg.norm(ends[1] - ends[0]) / depth:
            return None
        axes = [self._forearm_axis(det)] + ([np.asarray(det.forearm_dir, float)] if both else [])
        turns = [float(np.angle(np.exp(1j * (np.arctan2(du, dv) - np.arctan2(-d[0], -d[1])))))
                 for du, dv in axes]
        return min(turns, key=abs)

    def refine_palm(self, pose: Pose, palm_points: np.ndarray) -> Pose:
        """Beyond the paper: point-to-plane ICP of the model palm (and wrist) onto the palm points.

        The model's palm and the first ``palm_icp_wrist_m`` of its forearm (the wrist, which the
        parser often labels palm) are densely sampled once, in the hand frame (the mesh is a
        coarse hull). Each observed point is paired with its nearest sample, if that faces the
        camera and lies within ``palm_icp_first_pair_m`` on the first iteration (the start can be
        centimetres off) and ``palm_icp_max_pair_m`` after; each step is the linearized
        point-to-plane least squares for a change of rx, ry (about the palm centre) and of the
        palm centre. rz is kept: the turn about the palm normal, which a flat palm hardly fixes,
        is the forearm's. rx and ry stay inside the limits (eq. (1), or the config's tilt).
        """
        cfg = self.cfg
        P = palm_points
        if len(P) > cfg.palm_icp_points:
            P = P[np.linspace(0, len(P) - 1, cfg.palm_icp_points).astype(int)]
        lim = np.radians(self.limits_deg)
        S, SN, tree = self._palm_surface
        out = pose.copy()
        for k in range(cfg.palm_icp_iterations):
            R = euler_to_matrix(*out.rotation)                           # hand frame -> camera
            c = out.palm_center
            cut = cfg.palm_icp_first_pair_m if k == 0 else cfg.palm_icp_max_pair_m
            d, idx = tree.query((P - c) @ R, distance_upper_bound=cut)   # in the hand frame
            ok = np.isfinite(d)
            q = S[idx[ok]] @ R.T + c
            n = SN[idx[ok]] @ R.T
            facing = (n * -q).sum(1) > 0
            if facing.sum() < cfg.min_palm_points:
                break
            q, n, p = q[facing], n[facing], P[ok][facing]
            # Gauss-Newton step in (rx, ry, t): with R = Rz Ry Rx, d/drx turns about the hand's x
            # axis R e_x and d/dry about Rz e_y, both through the palm centre; rz stays
            rz = out.rotation[2]
            E = np.stack([R[:, 0], [-np.sin(rz), np.cos(rz), 0.0]], 1)
            A = np.hstack([np.cross(q - c, n) @ E, n])
            b = ((p - q) * n).sum(1)
            x = np.linalg.lstsq(A, b, rcond=None)[0]
            out.rotation[:2] = np.clip(out.rotation[:2] + x[:2], lim[:2, 0], lim[:2, 1])
            if cfg.palm_icp_translation:
                out.palm_center = c + x[2:]
        return out

    def _tip_targets(self, tips: dict, previous: Pose) -> dict:
        """Detected tips moved onto the model's fingertip definition (beyond the paper).

        The detected tip is the farthest *visible* surface point: in front of the bone axis
        and, with the rounded end lost at the silhouette, short of its end. Measured on the
        synthetic sequences (about 2.7 mm and 2 mm); near a stretched finger's full reach a
        2 mm shortfall is worth 10 degrees of PIP flexion, so it matters.
        """
        cfg = self.cfg
        J = self.model.forward(previous).joints
        out = {}
        for i, f in enumerate(FINGERS):
            x = tips.get(f)
            if x is None:
                out[f] = None
                continue
            x = np.asarray(x, float)
            toward_cam = -x / np.linalg.norm(x)
            d = x - J[4 + 4 * i - 1]                     # from the model's last joint
            d = d / max(np.linalg.norm(d), 1e-9)
            out[f] = x - cfg.tip_depth_offset_m * toward_cam + cfg.tip_along_offset_m * d
        return out
