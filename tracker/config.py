"""Every tunable constant of the tracker, in one place (lengths in metres, depths in mm).

Stages take their own section (``DetectConfig``, ``ParseConfig``, ...); :class:`TrackerConfig`
gathers them. Defaults follow the paper where it gives a number (c = 0.2 m in eq. 2) and were
measured on the synthetic benchmarks elsewhere.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace


@dataclass(frozen=True)
class DetectConfig:
    """Hand detection (paper section 5)."""

    #: eq. (2): foreground is depth < z0 + c
    band_m: float = 0.20
    #: readings farther than this are ignored (Kinect-class range for hands)
    max_depth_m: float = 1.5
    #: a depth step larger than this between 8-neighbours separates two objects (hand / body)
    jump_mm: float = 25.0
    #: smallest metric area of the object holding the hand (m^2); smaller blobs are specks
    min_area_m2: float = 0.002
    #: the palm is searched among pixels within this depth of the nearest hand reading
    palm_band_m: float = 0.15
    #: plausible radius of the largest inscribed palm circle (m), for a hand of scale 1
    palm_radius_m: tuple[float, float] = (0.018, 0.065)
    #: the smallest palm circle while tracking (m, scale 1): a palm turned edge-on shows only
    #: its thickness, an inscribed circle of 13 to 18 mm radius
    tracked_palm_radius_min_m: float = 0.009
    #: the hand region keeps pixels within this 3D distance of the palm centre (m, scale 1)
    hand_radius_m: float = 0.17
    #: at most this many clusters of an object's nearest readings seed the palm search (a far
    #: upright arm's hand and forearm end are about as near)
    near_clusters: int = 3
    #: a part split from the hand by depth steps is joined back (curled fingers, the palm
    #: behind them) only when its metric area is under this (m^2, scale 1; a flat hand with
    #: its wrist covers about 0.015): larger ones are surfaces behind the hand
    max_part_m2: float = 0.03
    #: thick pixels (distance to the contour > this share of the palm radius) outside the palm
    #: circle mark the forearm's side
    forearm_thickness: float = 0.5
    #: holes (no reading or background) enclosed by the hand and smaller than this share of
    #: its area are filled before the palm search (dropouts along curled fingers)
    max_hole: float = 0.05
    #: at most this many objects (nearest first) are examined as hand candidates
    max_candidates: int = 4
    #: a finger is thinner than this share of the palm radius; an object is hand-like when its
    #: thin parts around the palm cover at least min_fingers palm-disk areas
    finger_width: float = 0.4
    min_fingers: float = 0.25
    #: objects less than this much farther than the nearest one compete on hand-likeness (mm)
    rival_depth_mm: float = 60.0
    #: mean unit direction of the finger pixels above this: the fingers point one clear way
    finger_dir_strength: float = 0.5
    #: the cut line is the palm circle's tangent, moved out by this share of the radius
    cut_offset: float = 0.3
    #: Kalman-predicted local search: keep the local maximum unless the global one is larger
    #: than this factor times it, and search within this many palm radii of the prediction
    local_ratio: float = 1.7
    local_radius: float = 2.0
    #: other distance-transform peaks this wide (share of the widest) are palm candidates too
    peak_ratio: float = 0.6
    #: score bonus of the candidate at the Kalman prediction (scores are finger areas, 0..1)
    tracked_bonus: float = 0.3
    #: the palm's depth: this percentile of the readings in the palm circle
    palm_depth_percentile: float = 75.0
    #: while tracking, other candidates must have a radius within this share of the last one
    radius_change: float = 0.3
    #: the palm centre of the model is this far behind the palm's visible skin (m)
    palm_half_thickness_m: float = 0.013
    #: when tracking, the first search is a window this many hand radii around the prediction
    window_reach: float = 1.0
    #: Kalman filter noise (pixels)
    kalman_process_px: float = 3.0
    kalman_measure_px: float = 2.0


@dataclass(frozen=True)
class ParseConfig:
    """Hand parsing (paper section 6)."""

    #: ICP iterations and points used for the coarse alignment. 0: the reference is the last
    #: refined pose (tracker.refine), already on the hand; an ICP on top gave the same
    #: synthetic accuracy and fewer SR305 gesture tips (35 instead of 43 of 55 with the palm
    #: ICP, below)
    icp_iterations: int = 0
    icp_points: int = 200
    #: every n-th observed point is an ICP target
    icp_target_stride: int = 3
    #: ICP pairs farther apart than this are ignored (m)
    icp_max_pair_m: float = 0.03
    #: palm criterion 2: |depth - reference depth| within this (mm)
    palm_depth_mm: float = 15.0
    #: palm criterion 3: geodesic distance from the palm centre within this (m)
    palm_geodesic_m: float = 0.1
    #: graph edges between 8-neighbours closer than this in 3D (m)
    edge_max_m: float = 0.01
    #: feature lines: contour polygon tolerance (px) and shortest edge kept (px)
    line_epsilon_px: float = 1.5
    line_min_px: float = 6.0
    #: a line's sign is only defined within its span extended by this share of its length
    line_span_margin: float = 0.25
    #: eq. (6) lambda
    df_lambda: float = 0.1
    #: exemplar spiral search: depth agreement with the reference (mm), search radius (px)
    exemplar_depth_mm: float = 20.0
    exemplar_radius_px: int = 30
    #: the exemplar must also carry the class's label in F_L^ref (beyond the paper)
    exemplar_same_label: bool = True
    #: "ours": 3D distance likelihood to the reference part (sigma, m)
    nn_sigma_m: float = 0.004
    #: reference rendering resolution divisor (1 = full resolution)
    reference_downscale: int = 1


@dataclass(frozen=True)
class FingertipConfig:
    """3D fingertip localization (paper section 7)."""

    #: graph edges between 8-neighbours closer than tau in 3D (m)
    tau_m: float = 0.01
    #: build the graph on every n-th pixel in each direction (1 = every pixel, the paper);
    #: each tip is then moved to the full-resolution pixel that extends its path farthest.
    #: 2 costs 4.5 instead of 10.5 ms a frame, at the same accuracy on the six noisy sequences
    grid_step: int = 2
    #: edge weight factor beta across two parts (1 inside a part)
    beta_across: float = 10.0
    #: K, the number of geodesic-extremum passes (K >= 5): at least min_passes, then until
    #: every finger has a named candidate, at most passes (min_passes = passes: a fixed K)
    passes: int = 10
    min_passes: int = 5
    #: path reweighting: shortcut weight alpha1 * d_g, and f_s(d_g) = alpha2
    alpha1: float = 0.6
    alpha2: float = 0.3
    #: pseudo-count added to every label of a path's label histogram (keeps KL finite)
    label_smoothing: float = 0.5
    #: eq. (7): weight of the Hausdorff distance (per metre) against the KL divergence
    hausdorff_weight: float = 100.0
    #: a fingertip is reported when its geodesic distance is at least min_reach and the last
    #: tail_share of its path carries its finger's label at least min_label_share of the time
    min_reach_m: float = 0.07
    tail_share: float = 0.4
    min_label_share: float = 0.6
    #: the path's stretch on its finger must be at least this share of the finger's length
    min_finger_share: float = 0.5
    #: finger-end test: a tip lies at least this share of its finger's length from the
    #: finger's base joint (MCP, the thumb's CMC) of the reference pose; a fully curled
    #: finger's knuckles lie at about 0.5, its tip at 0.4, a tip at 60 % of a grasp at 0.76
    min_base_reach: float = 0.65
    #: a curled finger's tip, the end of its own part: hidden when more than occluded_share
    #: of the other hand readings within end_window (m) are occluder_mm nearer than it
    end_window_m: float = 0.01
    occluder_mm: float = 10.0
    occluded_share: float = 0.3
    #: geodesic distance of a stretched fingertip, for the confidence (m)
    expected_reach_m: float = 0.12
    #: open-hand naming at a (re)start (tracker.open_hand): a fingertip is a peak of the
    #: silhouette's geodesic distance this much above its saddle to any higher one (m); tips
    #: within this angle of the forearm's direction are the wrist's
    peak_prominence_m: float = 0.01
    fan_half_angle_deg: float = 60.0


@dataclass(frozen=True)
class PoseConfig:
    """Global rotation and inverse kinematics (paper section 8)."""

    #: fewest palm points for the PCA of v_n, and middle-finger pixels for v_t^-
    min_palm_points: int = 30
    min_middle_pixels: int = 15
    #: "ours": the palm plane by RANSAC (palm.palm_plane_inliers): inlier distance (m; 0 =
    #: all palm points), hypotheses, the weight of points behind the plane, and how many
    #: points score the hypotheses
    palm_ransac_m: float = 0.004
    palm_ransac_hypotheses: int = 64
    palm_ransac_behind_weight: float = 3.0
    palm_ransac_score_points: int = 400
    #: CCD: sweeps over the three free angles of each chain; each 1D step tries these offsets
    #: (degrees, both signs) from the current value and keeps the best (2 sweeps: 1.2 ms a
    #: frame less than 3, for about 0.1 to 0.25 deg more local error on noisy sequences 1, 4, 6)
    ccd_sweeps: int = 1
    ccd_steps_deg: tuple = (1.0, 3.0, 8.0, 20.0, 45.0)
    #: pull toward the predicted angles (per rad^2, against m^2 of fingertip error)
    prior_weight: float = 1e-5
    #: "ours": weight of the labelled finger points (mean squared distance to the phalanx
    #: surfaces, m^2), their cap, and how many points per finger are used
    points_weight: float = 10.0
    point_truncation_m: float = 0.015
    max_finger_points: int = 24
    min_finger_points: int = 8
    #: range of rz (degrees). The paper's eq. (1) allows -90 .. 90 (fingers upward); real
    #: users point their fingers anywhere, so the tracker allows the whole circle
    rz_range_deg: tuple = (-180.0, 180.0)
    #: range of rx and ry (degrees): the paper's eq. (1) allows -15 .. 15; a hand held up to a
    #: camera tilts further. None keeps eq. (1) (the tracker's pose_mode "paper" does)
    tilt_range_deg: tuple | None = (-60.0, 60.0)
    #: "ours": free-space term (chains fitted without a tip): points at these shares along
    #: the two distal segments must not lie in front of the observed surface by more than
    #: the margin (mm); the weight is per finger, against the fingertip's squared error (m^2)
    free_space_samples: tuple = (0.3, 0.6)
    free_space_margin_mm: float = 25.0
    free_space_weight: float = 2e-3
    #: "ours": a detected tip is dropped when the finger's points and free space cost this
    #: much more (same units as the IK cost, m^2) with it than without it (0 = never)
    tip_doubt: float = 3e-4
    #: "ours": point-to-plane ICP of the model palm and wrist onto the palm plane's points
    #: (iterations, points, pair cut-off on the first iteration and after, spacing of the
    #: model's surface samples, length of the forearm matched as the wrist). 0 since the whole
    #: pose is refined after this stage (tracker.refine): same synthetic accuracy, 1.3 ms
    #: less, more SR305 gesture tips found; with refine_pose off, 3 is the tracker's best
    palm_icp_iterations: int = 0
    palm_icp_points: int = 250
    palm_icp_first_pair_m: float = 0.06
    palm_icp_max_pair_m: float = 0.015
    palm_icp_spacing_m: float = 0.003
    palm_icp_wrist_m: float = 0.03
    #: ... and whether it may move the palm centre (else it only turns the hand about it)
    palm_icp_translation: bool = True
    #: "ours": the detected (visible-surface) tip lies this far in front of the model's
    #: fingertip and this far short of it along the finger (measured on synthetic sequences)
    tip_depth_offset_m: float = 0.0027
    tip_along_offset_m: float = 0.002
    #: a finger with nothing to fit (no tip; "ours": no labelled points either) moves this
    #: share of the way per frame toward the curled free angles (flex0, abd0, flex1 in
    #: degrees, FINGERS order)
    curl_rate: float = 0.3
    curled_free_deg: tuple = ((38.0, 12.0, 45.0), (82.0, 0.0, 98.0), (82.0, 0.0, 98.0),
                              (82.0, 0.0, 98.0), (82.0, 0.0, 98.0))


@dataclass(frozen=True)
class FitConfig:
    """The label-free fit measure (tracker.fit; defined in docs/conventions.md)."""

    #: the nearest reading is the nearest that survives an opening of this size (px)
    opening_px: int = 5
    #: the hand's readings: within band_mm of that nearest reading, in the largest 8-connected
    #: blob whose own nearest reading is within blob_near_mm of it, and within cut_m (3D) of
    #: the blob's nearest point
    band_mm: float = 150.0
    blob_near_mm: float = 100.0
    cut_m: float = 0.25
    #: model to data: a skin vertex is explained by a hand reading within slack_m (a dilation)
    #: of its pixel at or in front of its depth plus behind_mm
    slack_m: float = 0.004
    behind_mm: float = 40.0
    #: a frame fits when data to model < max_data_to_model_mm and model to data < max_model_to_data
    max_data_to_model_mm: float = 8.0
    max_model_to_data: float = 0.15
    #: the tracker also counts a frame bad (a start follows, tracker.pipeline) when more than
    #: max_unexplained of the hand's points lie farther than unexplained_mm from the skin,
    #: though it fits: a model folded into a fist over an open real hand explains the palm
    #: (data to model 6 mm, model to data 1 %) and leaves the fingers out. On the real SR305
    #: frames held still, those above 0.1 had lost 99 % of their tips, those below 9 %; on
    #: the variation cells no frame passes 0.11
    unexplained_mm: float = 15.0
    max_unexplained: float = 0.15
    #: the distance to the palm and forearm skin: spacing of their surface samples and of
    #: their distance grids (m)
    sample_spacing_m: float = 0.0015
    grid_step_m: float = 0.0025


@dataclass(frozen=True)
class RefineConfig:
    """Whole-pose refinement against the depth (tracker.refine). Weights are per mean squared
    residual in m^2 (data, silhouette, free space), per squared tip error (m^2), and per
    squared change from the reference pose (m^2, rad^2)."""

    #: iterations on a tracked frame (from the paper stages' pose) and after a start
    iterations: int = 3
    #: ... from the motion's prediction (TrackerConfig.refine_prediction), which starts near
    #: the last frame's answer
    prediction_iterations: int = 3
    start_iterations: int = 8
    #: the hand's silhouette is dilated by this (px) before model samples off it are pulled in
    silhouette_slack_px: int = 1
    #: Levenberg-Marquardt damping at the start, and the step (largest parameter change) below
    #: which it has converged
    damping: float = 1e-2
    converged: float = 2e-4
    #: largest step of one iteration: translation (m), rotation, finger and wrist angles (rad)
    max_step: tuple = (0.01, 0.15, 0.3, 0.15)
    #: the hand's points used (evenly drawn)
    max_points: int = 400
    data_weight: float = 1.0
    #: Cauchy scale of the data residuals (m)
    data_sigma_m: float = 0.01
    #: choosing among starts (PoseRefiner.score): data-to-model distances are capped at
    #: data_cap_m; the scales of the mean capped distance (m), of the share of skin off the
    #: hand, and of the distance of the model's tips to named ones (m)
    data_cap_m: float = 0.015
    score_scales: tuple = (0.003, 0.05, 0.01)
    #: a start's per-finger search (tracker.finger_search): the MCP and PIP flexions tried
    #: for each of the four fingers (degrees), and the thumb's CMC flexion, CMC abduction and
    #: MCP flexion
    search_grid_deg: tuple = (0.0, 30.0, 60.0, 90.0)
    search_thumb_deg: tuple = ((-10.0, 20.0, 50.0), (-10.0, 20.0, 50.0), (0.0, 30.0, 60.0))
    #: the same search on every tracked frame, on this many of the hand's points (0: only at
    #: starts): about 2 ms a frame, and a refinement more on the frames whose search changes
    #: a finger
    tracked_search_points: int = 200
    #: that search keeps a finger whose detected tip is trusted (Tracker._trusted_tips) within
    #: this distance of it, in 3D (the detected tip lies about 5 mm from the true one; a 30 deg
    #: fold of the PIP moves a pinky's tip about 25 mm)
    search_tip_gate_m: float = 0.02
    silhouette_weight: float = 1.0
    free_space_weight: float = 0.5
    free_space_margin_m: float = 0.015
    #: the detected tips' pull at a start (named tips of an open hand)
    tip_weight: float = 0.1
    #: on tracked frames, the detected tips hold the model's in the image (0: not at all):
    #: the weight; the dead zone, in m at the tip's depth plus pixels (the visible tip lies a
    #: few mm off the model's, and a pixel is 2 to 3 mm at the working resolution); and the
    #: gate (a detected tip farther than this from the predicted model tip is not used). On
    #: real frames held still they keep about 72 % of the tips instead of 56 %; without the
    #: gate the synthetic grasps lost 10 to 30 % (a curled finger's knuckle taken for its
    #: tip), with a dead zone of 4 mm + 1 px the variation cells 3 to 19 %
    tracked_tip_weight: float = 0.1
    tracked_tip_slack_m: float = 0.007
    tracked_tip_slack_px: float = 1.0
    tracked_tip_gate_m: float = 0.015
    prior_translation: float = 1e-3
    prior_rotation: float = 1e-5
    prior_finger: float = 1e-6
    prior_wrist: float = 1e-6
    #: skin samples per cm^2 for the silhouette and free-space terms; the forearm's only
    #: within this of the wrist
    silhouette_samples: float = 1.0
    forearm_reach_m: float = 0.08


@dataclass(frozen=True)
class HypothesisConfig:
    """Candidate starts (tracker.hypotheses), each refined briefly; the best fit is kept."""

    #: turns in the image plane of the stages' pose (degrees)
    rz_steps_deg: tuple = (-40.0, 40.0)
    #: fingers curled by these shares of the way to a fist (free angles as PoseConfig's)
    curl_shares: tuple = (0.6,)
    curled_free_deg: tuple = ((38.0, 12.0, 45.0), (82.0, 0.0, 98.0), (82.0, 0.0, 98.0),
                              (82.0, 0.0, 98.0), (82.0, 0.0, 98.0))
    #: refinement iterations given to each candidate, then to the best
    brief_iterations: int = 3
    #: the best this many candidates after their brief refinement are each searched finger
    #: by finger and refined fully, and the best of those kept: after 3 iterations the scores
    #: of the right start and of a wrong one can lie 0.1 apart, either way
    finalists: int = 2
    #: added to the score of the back of the hand toward the camera: the depth hardly tells
    #: it from the palm (the model's palm is nearly as thick on both sides), and a player
    #: faces the camera with the palm; the score's units are RefineConfig.score_scales
    back_cost: float = 1.0
    #: the fit stays bad this many frames: try the candidates again
    recover_after: int = 3
    #: a recovery also tries a fresh start (the first frame's, without the last pose)
    recover_fresh: bool = True


@dataclass(frozen=True)
class ShapeConfig:
    """The hand's size and finger lengths, estimated while tracking (tracker.shape)."""

    #: frames summed before each step of the shape; after a step smaller than near, the
    #: next window is twice as long, up to max_window
    window: int = 4
    near: float = 0.02
    max_window: int = 16
    #: a step that changes the shape by less than this share freezes it; at most max_steps
    settle: float = 0.006
    max_steps: int = 12
    #: the Gauss-Newton step is taken this many times over (its linearization, correspondences
    #: held, sees only part of the way), at most max_step (relative change); the bounds of
    #: the scale and the finger factors
    step_gain: float = 1.5
    max_step: float = 0.12
    scale_range: tuple = (0.6, 1.4)
    finger_range: tuple = (0.8, 1.2)
    #: priors on the relative change: the scale's, and the finger factors' toward 1 (in
    #: the energy's units: a finger seen well outweighs it, one not seen stays near 1)
    prior_scale: float = 1e-6
    prior_finger: float = 3e-5
    #: the build (the fingers' thickness, the palm's width) may be estimated too, under this
    #: prior toward the model's proportions, within these bounds. Off: on rendered hands it
    #: fixes fingers 20 % thicker or 15 % thinner and palms 10 % narrower or wider than the
    #: model's (bench variation's build cells), but on the real SR305 frames it is not
    #: determined: the open hand's frames held still read 0.77 to 1.3 (thickness) and 0.85 to
    #: 1.2 (width), at the bounds, and pulled the scale from 0.93-0.97 to 0.82-1.16
    estimate_thickness: bool = False
    estimate_palm_width: bool = False
    prior_build: float = 3e-6
    #: and only from frames with at least this many fingers straight (as above)
    build_straight_fingers: int = 5
    thickness_range: tuple = (0.75, 1.3)
    palm_width_range: tuple = (0.85, 1.2)
    #: a frame is summed when its fit is ok and at least this many fingers are straight
    #: (mean flexion of their joints under straight_deg)
    straight_fingers: int = 3
    straight_deg: float = 30.0
    #: once a step has come near the answer, frames with folded fingers are summed too
    folded_once_near: bool = True
    #: a frozen shape thaws when the fit stays bad this many frames
    thaw_after: int = 45
    #: before the shape is estimated, a start on an open hand also tries the scales that the
    #: detected palm circle's radius (that of the model's open hand at scale 1, measured on
    #: renders: 42.6 mm, linear in the scale from 0.8 to 1.2) and the fingers' reach suggest,
    #: when they differ from the current scale by more than start_scale_step; the fit decides
    #: (real palms read some 10 % larger than the model's, their reach some 5 % smaller: the
    #: SR305 hand, calibrated to 0.97, reads 1.02 to 1.09 and 0.89 to 0.98)
    palm_radius_m: float = 0.0426
    start_scale_step: float = 0.05


@dataclass(frozen=True)
class CleanConfig:
    """Readings dropped before detection, and wide frames binned (tracker.clean). Dropped:
    those fewer than ``min_support`` of whose 8 neighbours lie within max(min_tolerance_mm,
    slope x footprint) of them; 0 keeps every reading. (Measured on the ToF camera model, 90
    frames: single-finger 1.60 -> 1.19 deg, grasp 2.70 -> 2.07; two neighbours needed, or 6
    mm, dropped real SR305 edge readings and lost tips there.)"""

    min_support: int = 1
    #: also drop readings with a neighbour nearer and another farther, each by more than the
    #: tolerance (a mixed reading lies between the surfaces of a depth edge), on frames where
    #: they are at least this share of the readings beside a step (1: never)
    between_share: float = 0.15
    min_tolerance_mm: float = 10.0
    #: surfaces turned up to atan(slope) from the ray keep their readings (3: 72 deg)
    slope: float = 3.0
    #: a frame wider than TrackerConfig.max_width is binned to the working size, each pixel
    #: the mean of its block's readings on one surface (False: subsampled, one reading of each
    #: block kept)
    bin: bool = True


@dataclass(frozen=True)
class TrackerConfig:
    clean: CleanConfig = field(default_factory=CleanConfig)
    detect: DetectConfig = field(default_factory=DetectConfig)
    parse: ParseConfig = field(default_factory=ParseConfig)
    fingertips: FingertipConfig = field(default_factory=FingertipConfig)
    pose: PoseConfig = field(default_factory=PoseConfig)
    fit: FitConfig = field(default_factory=FitConfig)
    refine: RefineConfig = field(default_factory=RefineConfig)
    hypotheses: HypothesisConfig = field(default_factory=HypothesisConfig)
    shape: ShapeConfig = field(default_factory=ShapeConfig)
    #: refine the paper stages' pose against the depth (tracker.refine; False: the paper's
    #: stages alone, as before)
    refine_pose: bool = True
    #: rz of a tracked frame from the forearm's direction (False: the last pose's, the wrist
    #: then bends in the refinement, the forearm only pulling through the wrist's prior)
    forearm_rz: bool = True
    #: when the stages' global rotation and the motion's prediction differ by more than this
    #: (degrees), both are refined and the better fit kept (None: the stages' alone). A
    #: fast turn of the hand leaves the stages behind; the refinement then bends the wrist
    #: and folds fingers to explain it
    turn_check_deg: float | None = 4.0
    #: the tracker's own hand: the detected object within this of the palm centre (m, scale 1)
    hand_reach_m: float = 0.2
    #: on a tracked frame the hand also holds the readings on the parsing's reference model's
    #: fingers (the last pose, aligned) within this depth of its surface (mm; 0: none)
    reference_join_mm: float = 30.0
    #: ... or within this many pixels of them, and the pieces of the frame (split by depth
    #: steps) those readings lie in, up to this many pixels each (a finger's tip, not a body)
    reference_join_px: int = 4
    reference_join_max_px: int = 400
    #: the tracker's per-frame fit measures this many of the hand's points
    fit_points: int = 600
    #: wider frames are tracked at 1/2, 1/3, ... of their size, to at most this width (px)
    max_width: int = 320
    #: frames without a hand after which the tracker starts again from an open hand
    lost_frames: int = 2
    #: the tracker starts again when the detected palm is this far from the last pose's, or
    #: the forearm turned by this much (a cut in the video)
    restart_jump_m: float = 0.08
    restart_turn_deg: float = 40.0
    #: ... or when more than this many seconds passed since the last tracked frame (frames
    #: taken far apart are not a video)
    restart_gap_s: float = 0.25
    #: a start tries this many detected objects (the detection's, then the frame's other
    #: plausible ones): a body nearer than the hand; the best fit is kept
    start_detections: int = 3
    #: parse-fingertips-pose passes on a (re)starting frame, from the open-hand guess
    init_passes: int = 2
    #: share of the last frame-to-frame change of the global pose added to the reference
    prediction_gain: float = 0.5
    #: a tracked frame's refinement also starts from that prediction (the last pose, moved
    #: on), and keeps the better fit (Tracker._refine_tracked)
    refine_prediction: bool = True
    #: the last pose itself, unrefined, is a candidate too: on the real SR305 open hand held
    #: still 30 frames the model kept 100 / 93 % of its tips (still / sliding 1 px a frame)
    #: instead of 84 / 82 %
    keep_last: bool = True

    def estimating_build(self) -> "TrackerConfig":
        """This config with the build (the fingers' thickness, the palm's width) estimated too
        (ShapeConfig.estimate_thickness, estimate_palm_width; ``--estimate-build``)."""
        return replace(self, shape=replace(self.shape, estimate_thickness=True, estimate_palm_width=True))
