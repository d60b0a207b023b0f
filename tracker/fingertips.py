"""3D fingertip localization and labeling (paper section 7).

A graph over the hand's point cloud F_V (8-neighbours closer than tau; weight beta * d with
beta = 1 inside a part and 10 across parts, from the parsing labels) is made connected by
joining every component to the palm centre's by its nearest vertices. Fingertip candidates are
found one by one as geodesic extrema from the palm centre (Dijkstra); after each, the path to it
is reweighted: a shortcut edge of weight alpha1 * d_g from the palm centre to the candidate, and
the edges at each path point shrunk by a biquadratic f_s with f_s(0) = 1, f_s(d_g) = alpha2, so
the next extremum lies on another finger. The K >= 5 candidates are clustered by a K-medoids in
the metric of eq. (7), the KL divergence of the part labels along their paths plus the
Hausdorff distance of the paths; each cluster's farthest candidate is a fingertip, named by the
label that dominates its path.

Beyond the paper, given the finger bases of the parsing's reference pose: the finger-end test
(a tip lies at least ``min_base_reach`` of its finger's length from its base, where a curled
finger's knuckle, a fist's extremum, lies at about half), and for fingers left without a tip
the end of the finger's own part (a thumb flexed across the palm touches it, so its extremum
from the palm centre is its knuckle), when that end passes the test and is not occluded.

Implementation: the graph is one CSR matrix per frame (graph.SearchGraph) whose weights are
reweighted in place; every search starts from a super-source with an edge of weight 0 to the
palm centre and one per shortcut. The passes stop after min_passes (K >= 5) once each finger has
a named candidate, at most ``passes``. With at most five named candidates (none at distance 0)
the five clusters are the candidates themselves, so the Hausdorff distances are skipped.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree
from scipy.spatial.distance import cdist

from .config import FingertipConfig
from .detect import Detection
from .graph import OFFSETS_8, SearchGraph, point_graph
from .model import FINGER_LABEL, FINGERS, LABELS, HandModel, HandShape

_N_LABELS = 8
_FINGER_LABELS = np.array([LABELS[f] for f in FINGERS])


@dataclass
class Candidate:
    """One geodesic extremum with its shortest path from the palm centre."""

    vertex: int
    geodesic: float            # first-pass geodesic distance from the palm centre (m)
    path: np.ndarray           # vertex ids from the palm centre to the candidate
    labels: np.ndarray         # (8,) label distribution along the path (smoothed)
    finger: str | None = None  # its name, when it ends on the finger that dominates its path
    share: float = 0.0         # share of the path's tail on that finger


@dataclass
class Fingertip:
    finger: str
    position: np.ndarray       # (3,) m, camera frame
    pixel: np.ndarray          # (2,) (u, v)
    geodesic: float            # m
    confidence: float          # 0..1
    path: np.ndarray           # (n, 2) pixel (row, column) of the path from the palm centre


@dataclass
class FingertipResult:
    tips: dict[str, Fingertip]
    candidates: list[Candidate]
    clusters: np.ndarray                 # cluster index of each candidate
    pixels: np.ndarray                   # (N, 2) graph vertices (row, column)
    timing: dict = field(default_factory=dict)

    def positions(self) -> dict[str, list | None]:
        return {f: (self.tips[f].position.tolist() if f in self.tips else None) for f in FINGERS}

    def pixels_of_tips(self) -> dict[str, list | None]:
        return {f: (self.tips[f].pixel.tolist() if f in self.tips else None) for f in FINGERS}


def biquadratic_shrink(d: np.ndarray, d_max: float, alpha2: float) -> np.ndarray:
    """f_s: 1 at d = 0, alpha2 at d = d_max, non-increasing, quartic in d/d_max (d >= 0)."""
    x = np.minimum(d / max(d_max, 1e-9), 1.0)
    x **= 4
    x *= 1.0 - alpha2
    return 1.0 - x


def kl_divergence(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """D_KL(p || q) for rows of distributions (smoothed, so finite)."""
    return np.sum(p * np.log(p / q), axis=-1)


def hausdorff(a: np.ndarray, b: np.ndarray, symmetric: bool = False) -> float:
    """Hausdorff distance between paths ``a`` and ``b`` (m).

    By default the smaller of the two directed distances: a path that runs along part of
    another (a candidate found midway up a finger already taken) is at distance ~0 from it,
    where the symmetric distance would be the length of the part it misses.
    """
    H = directed_hausdorff_matrix([a, b])
    return float(max(H[0, 1], H[1, 0]) if symmetric else min(H[0, 1], H[1, 0]))


def directed_hausdorff_matrix(paths: list[np.ndarray],
                              points: np.ndarray | None = None) -> np.ndarray:
    """H[a, b] = max over points of path a of the distance to the nearest point of path b.

    ``paths`` are point arrays, or vertex ids into ``points``: then each vertex shared by
    several paths (the stretch near the palm centre) is measured once.
    """
    starts = np.cumsum([0] + [len(p) for p in paths[:-1]])
    if points is None:
        pts = np.vstack(paths)
        nearest = np.minimum.reduceat(cdist(pts, pts), starts, axis=1)       # (N, k)
        return np.maximum.reduceat(nearest, starts, axis=0)                  # (k, k)
    ids, inv = np.unique(np.concatenate(paths), return_inverse=True)
    pts = points[ids]
    # (k, U): distance of each distinct vertex to each path (the matrix is symmetric)
    nearest = np.minimum.reduceat(cdist(pts, pts)[inv], starts, axis=0)
    return np.maximum.reduceat(nearest[:, inv], starts, axis=1).T            # (k, k)


def k_medoids(D: np.ndarray, k: int, iterations: int = 20) -> np.ndarray:
    """Cluster index of each item for a dissimilarity matrix ``D`` (K-means in metric space).

    Farthest-first initial medoids, then alternate assignment and medoid update.
    """
    n = len(D)
    k = min(k, n)
    medoids = [int(np.argmax(D.sum(1)))]
    while len(medoids) < k:
        medoids.append(int(np.argmax(D[:, medoids].min(1))))
    medoids = np.array(medoids)
    clusters = np.arange(k)[:, None]
    for _ in range(iterations):
        members = np.argmin(D[:, medoids], axis=1)[None, :] == clusters       # (k, n)
        # each cluster's new medoid: its member of least summed dissimilarity to the others
        cost = np.where(members[:, None, :], D[None, :, :], 0.0).sum(2)
        new = np.where(members.any(1), np.where(members, cost, np.inf).argmin(1), medoids)
        if np.array_equal(new, medoids):
            break
        medoids = new
    return np.argmin(D[:, medoids], axis=1)


def _nearest_pairs(g, comp: np.ndarray, main: np.ndarray, other: np.ndarray):
    """For every connected component of ``other`` vertices, its vertex nearest in 3D to a
    vertex of ``main``, that vertex and their distance: arrays (other, main, distance)."""
    points = g.points
    main_ids = np.flatnonzero(main)
    other_ids = np.flatnonzero(other)
    oc = comp[other_ids]
    if len(other_ids) * len(main_ids) <= 50_000:         # a few stray pixels: all pairs
        D = cdist(points[other_ids], points[main_ids])
        idx = D.argmin(1)
        d = D[np.arange(len(other_ids)), idx]
        order = np.lexsort((d, oc))
        first = order[np.r_[True, oc[order][1:] != oc[order][:-1]]]
        return other_ids[first], main_ids[idx[first]], d[first]
    tree = cKDTree(points[main], balanced_tree=False, compact_nodes=False)
    # nearest main vertex of every other vertex; a search bounded by r is much faster, and
    # exact for a component with a vertex closer than r (its nearest pair); the others are
    # searched again with a larger bound
    d = np.full(len(other_ids), np.inf)
    idx = np.zeros(len(other_ids), np.int64)
    todo = np.arange(len(other_ids))
    for r in (0.02, 0.05, np.inf):
        d[todo], idx[todo] = tree.query(points[other_ids[todo]], distance_upper_bound=r)
        done = np.zeros(comp.max() + 1, bool)
        done[oc[todo][np.isfinite(d[todo])]] = True
        todo = todo[~done[oc[todo]]]
        if not todo.size:
            break
    idx = np.minimum(idx, len(main_ids) - 1)     # (inf distances: never a component's best)
    # per component, its vertex nearest to the main component
    order = np.lexsort((d, oc))
    first = order[np.r_[True, oc[order][1:] != oc[order][:-1]]]
    return other_ids[first], main_ids[idx[first]], d[first]


class FingertipDetector:
    """Fingertips of a parsed hand (paper section 7).

    Parameters
    ----------
    config : FingertipConfig
    scale : float
        Hand size factor; scales the lengths of the config.
    """

    def __init__(self, config: FingertipConfig = FingertipConfig(), scale: float = 1.0,
                 model: HandModel | None = None):
        self.cfg = config
        self.scale = scale
        model = model or HandModel(HandShape(scale=scale))
        self.finger_lengths = {f: float(np.sum(model.lengths[f])) for f in FINGERS}

    def detect(self, det: Detection, labels: np.ndarray, reweight: bool = True,
               cluster: bool = True, bases: np.ndarray | None = None) -> FingertipResult:
        """Fingertips from the detection ``det`` and the parsing ``labels`` (H, W).

        ``reweight`` and ``cluster`` switch the paper's path reweighting and K-means off (for
        the ablations of the benchmark): without clustering every candidate is named by its
        path's label and the farthest per finger is kept. ``bases`` (5, 3), the base joints
        of the fingers (MCP; the thumb's CMC) in the parsing's reference pose, enable the
        finger-end test: a tip lies at least ``min_base_reach`` of its finger's length from
        its base, where a curled finger's knuckle lies at about half.
        """
        cfg = self.cfg
        t0 = time.perf_counter()
        # beyond the paper: the graph may be built on every s-th pixel (s = grid_step), the
        # 8-neighbourhood then spanning s pixels; vertex pixels are reported at full resolution
        s = max(1, int(cfg.grid_step))
        # F_V is the hand: the bit of wrist the parser labels forearm is left out (the paper's
        # detection cuts the forearm off; its parts are palm and fingers only)
        lab = labels[det.pixels[:, 0], det.pixels[:, 1]].astype(np.int64)
        hand = lab != LABELS["forearm"]
        if not hand.any():
            hand[:] = True
        if s == 1:
            g = point_graph(det.pixels[hand], det.points[hand], det.mask.shape,
                            cfg.tau_m * self.scale)
            lab = lab[hand]
        else:
            # the hand pixels on the grid, as pixels of the image subsampled by s (row-major)
            on = hand & (det.pixels[:, 0] % s == 0) & (det.pixels[:, 1] % s == 0)
            H, W = det.mask.shape
            g = point_graph(det.pixels[on] // s, det.points[on], (-(-H // s), -(-W // s)),
                            cfg.tau_m * self.scale * s)
            g.pixels = g.pixels * s
            # an edge spans s pixels: it must not jump a gap of the hand (between two fingers
            # side by side), so the pixel halfway along it must be a hand pixel too
            inside = np.zeros((H + s, W + s), bool)
            inside[tuple(det.pixels[hand].T)] = True
            half = (np.asarray(OFFSETS_8) * (s // 2))[None]                        # (1, 8, 2)
            mid = g.pixels[:, None] + half
            cut = (g.neighbours >= 0) & ~inside[mid[..., 0], mid[..., 1]]
            g.neighbours[cut], g.lengths8[cut] = -1, np.inf
            lab = labels[g.pixels[:, 0], g.pixels[:, 1]].astype(np.int64)
        # beta: 1 inside a part, beta_across between two (cells without an edge stay inf)
        w8 = np.where(lab.take(g.neighbours) == lab[:, None], g.lengths8,
                      cfg.beta_across * g.lengths8)
        src = g.nearest_vertex(det.palm_px)
        graph = SearchGraph(g.neighbours, w8, src)
        first = graph.search()
        reached = np.isfinite(first[0])
        if not reached.all():
            # beyond the paper: a pixel with no 8-neighbour within tau (depth noise, or a bit
            # of wrist the forearm cut left) is left out, not joined
            join = ~reached & (graph.counts > 0)
            if join.any():
                first = self._connect(g, graph, join, *first)
        t1 = time.perf_counter()
        cands = self._candidates(graph, first, g.points, lab, reweight, bases)
        t2 = time.perf_counter()
        clusters, tips = self._select(cands, g, lab, cluster)
        if bases is not None and len(tips) < len(FINGERS):
            tips.update(self._finger_ends(g, lab, labels, bases, det, set(FINGERS) - set(tips)))
        if s > 1:
            self._refine(tips, det, labels, s)
        t3 = time.perf_counter()
        timing = {"graph": (t1 - t0) * 1e3, "extrema": (t2 - t1) * 1e3, "select": (t3 - t2) * 1e3}
        return FingertipResult(tips=tips, candidates=cands, clusters=clusters, pixels=g.pixels,
                               timing=timing)

    # ---- graph connectivity
    @staticmethod
    def _connect(g, graph: SearchGraph, join: np.ndarray, dist: np.ndarray, pred: np.ndarray):
        """Join the connected components of ``graph`` made of ``join`` vertices to the palm
        centre's by their nearest vertices; ``dist``, ``pred``: the search from the palm
        centre before, which reached its component only; returns them for the joined graph."""
        # on the symmetric matrix, strong components are the connected components (the
        # super-source is one of its own)
        _, comp = connected_components(graph.matrix, directed=True, connection="strong")
        main = np.isfinite(dist)
        other, a, w = _nearest_pairs(g, comp[:-1], main, join)
        entries = graph.add_edges(other, a, w + 1e-6)
        # the joined components from their one edge in: the rest keeps its distances
        d, p = graph.search_from(other, dist[a] + graph.data[entries[1]], cut=entries[0])
        dist, pred = dist.copy(), pred.copy()
        dist[~main], pred[~main] = d[~main], p[~main]
        pred[other] = a
        return dist, pred

    # ---- geodesic extrema with path reweighting
    def _candidates(self, graph: SearchGraph, first, points, lab, reweight: bool,
                    bases: np.ndarray | None = None) -> list[Candidate]:
        """K passes of Dijkstra over ``graph`` (its weights are changed in place), the first
        one given (``first``: distances, predecessors): at least min_passes, then until every
        finger has a named candidate, at most ``passes``."""
        cfg = self.cfg
        cands: list[Candidate] = []
        first_dist = None
        fs = np.ones(graph.n)
        names = set()
        smooth = cfg.label_smoothing
        for k in range(cfg.passes):
            dist, pred = first if k == 0 else graph.search()
            if first_dist is None:
                first_dist = dist
            c = int(dist.argmax())
            d_g = dist[c]
            if not np.isfinite(d_g):                 # (every vertex is reachable, normally)
                c = int(np.argmax(np.where(np.isfinite(dist), dist, -1.0)))
                d_g = dist[c]
            if not d_g > 0:
                break
            path = graph.path(pred, c)
            path_lab = lab[path]
            hist = np.bincount(path_lab, minlength=_N_LABELS) + smooth
            cand = Candidate(vertex=c, geodesic=float(first_dist[c]), path=path,
                             labels=hist / (len(path) + _N_LABELS * smooth))
            self._name(cand, points, path_lab, hist, bases)
            cands.append(cand)
            names.add(cand.finger)
            if k + 1 >= cfg.min_passes and len(names - {None}) == len(FINGERS):
                break
            if not reweight:    # the original method of [16]: a zero-cost edge, nothing else
                graph.add_shortcut(c, 1e-9)
                continue
            graph.add_shortcut(c, cfg.alpha1 * d_g)             # 1. the shortcut edge
            fs[path] = biquadratic_shrink(dist[path], d_g, cfg.alpha2)   # 2. shrink the path
            graph.scale_incident(fs, path)
            fs[path] = 1.0
        return cands

    # ---- clustering and naming
    def _name(self, c: Candidate, points: np.ndarray, path_lab: np.ndarray,
              hist: np.ndarray, bases: np.ndarray | None = None) -> None:
        """Name ``c`` by the label dominating its path (labels ``path_lab``, histogram
        ``hist``), if it ends on that finger."""
        cfg = self.cfg
        if c.geodesic < cfg.min_reach_m * self.scale:
            return
        f = int(hist[_FINGER_LABELS].argmax())                # the dominating finger label
        name = FINGERS[f]
        # the tip end of the path must be that finger: a curled finger's or the wrist's
        # extremum ends on palm or forearm
        on = path_lab == _FINGER_LABELS[f]
        n = len(on)
        n_tail = n - int(n * (1 - cfg.tail_share))
        share = np.count_nonzero(on[n - n_tail:]) / n_tail if n_tail else 0.0
        if share < cfg.min_label_share:
            return
        # beyond the paper: the stretch of path on the finger must be a good part of the
        # finger's length; a curled finger shows a foreshortened stub ending at a knuckle
        p = points[c.path]
        seg = (p[1:] - p[:-1])[on[1:] & on[:-1]]
        finger_len = float(np.sqrt((seg * seg).sum(1)).sum())
        if finger_len < cfg.min_finger_share * self.finger_lengths[name]:
            return
        # beyond the paper: the finger-end test (a fist's extrema are its knuckles)
        if bases is not None and not self._ends_finger(points[c.vertex], bases, f):
            return
        c.finger, c.share = name, share

    def _ends_finger(self, point: np.ndarray, bases: np.ndarray, k: int) -> bool:
        """The finger-end test: ``point`` lies at least ``min_base_reach`` of the length of
        finger ``k`` (FINGERS index) from its base ``bases[k]``."""
        reach = self.cfg.min_base_reach * self.finger_lengths[FINGERS[k]]
        return bool(np.linalg.norm(point - bases[k]) >= reach)

    def _finger_ends(self, g, lab: np.ndarray, labels: np.ndarray, bases: np.ndarray,
                     det: Detection, missing: set) -> dict[str, Fingertip]:
        """Beyond the paper: the tips of curled fingers, which the extrema from the palm centre
        miss (a tip touching the palm is a shortcut back to it, so the extremum is the
        knuckle; a thumb flexed across the palm, mostly). The end of a finger's own part,
        geodesically farthest from its base within the part, is its tip when the part is long
        enough (``min_finger_share`` of the finger), the end passes the finger-end test and
        is not hidden: a tip occluded by a nearer surface is no tip."""
        cfg = self.cfg
        out = {}
        px_per_m = det.palm_radius_px / max(det.palm_radius_m, 1e-6)   # at the palm's depth
        r = max(2, int(round(cfg.end_window_m * self.scale * px_per_m)))
        todo = []                          # (finger index, its vertices, source)
        for f in missing:
            k = FINGERS.index(f)
            ids = np.flatnonzero(lab == _FINGER_LABELS[k])
            if len(ids) >= 10:
                src = ids[int(np.argmin(np.linalg.norm(g.points[ids] - bases[k], axis=1)))]
                todo.append((k, ids, src))
        if not todo:
            return out
        # one search over the edges inside a part: the parts are apart, so one multi-source
        # Dijkstra gives each finger's own geodesic from its base
        nb = g.neighbours
        same = (nb >= 0) & (lab.take(np.maximum(nb, 0)) == lab[:, None])
        a, c = np.nonzero(same)
        n = len(lab)
        m = sp.csr_matrix((g.lengths8[a, c], (a, nb[a, c])), shape=(n, n))
        dist = dijkstra(m, directed=True, indices=[src for _, _, src in todo], min_only=True)
        for k, ids, src in todo:
            f = FINGERS[k]
            d = np.where(np.isfinite(dist[ids]), dist[ids], -1.0)
            e = ids[int(d.argmax())]
            if dist[e] < cfg.min_finger_share * self.finger_lengths[f] or \
                    not self._ends_finger(g.points[e], bases, k):
                continue                 # too short a part, or the finger-end test fails
            v, u = g.pixels[e]
            z = -g.points[e, 2] * 1e3
            win = (slice(max(0, v - r), v + r + 1), slice(max(0, u - r), u + r + 1))
            dz = det.depth_mm[win]
            other = (dz > 0) & (labels[win] != _FINGER_LABELS[k])
            if other.any() and np.mean(dz[other] < z - cfg.occluder_mm) > cfg.occluded_share:
                continue
            out[f] = Fingertip(finger=f, position=g.points[e].copy(),
                               pixel=np.array([u, v], float), geodesic=float(dist[e]),
                               confidence=0.5, path=g.pixels[[src, e]])
        return out

    def _refine(self, tips: dict, det: Detection, labels: np.ndarray, s: int) -> None:
        """On a coarse graph (grid_step s > 1): move each tip to the full-resolution pixel of
        its finger within s pixels that extends its path farthest (the extremum between the
        coarse grid's pixels)."""
        pv, pu = det.pixels.T
        lab = labels[pv, pu]
        reach = self.cfg.tau_m * self.scale * s
        for name, tip in tips.items():
            path = tip.path
            if len(path) < 2:
                continue
            (v0, u0), (vb, ub) = path[-1], path[max(0, len(path) - 4)]
            direction = tip.position - det.points[np.flatnonzero((pv == vb) & (pu == ub))[0]]
            norm = np.linalg.norm(direction)
            if not norm > 0:
                continue
            win = np.flatnonzero((np.abs(pv - v0) <= s) & (np.abs(pu - u0) <= s)
                                 & (lab == FINGER_LABEL[name]))
            off = det.points[win] - tip.position
            ahead = (off @ direction) / norm
            ahead[np.linalg.norm(off, axis=1) >= reach] = -np.inf
            if len(win) and ahead.max() > 0:
                k = win[int(np.argmax(ahead))]
                tip.position = det.points[k].copy()
                tip.pixel = det.pixels[k][::-1].astype(float)

    def _select(self, cands: list[Candidate], g, g_lab: np.ndarray, cluster: bool):
        """Cluster the named candidates, keep the farthest of each cluster."""
        cfg = self.cfg
        clusters = np.full(len(cands), -1)
        named = [(i, c.finger, c.share) for i, c in enumerate(cands) if c.finger is not None]
        if not named:
            return clusters, {}
        idx = [i for i, _, _ in named]
        k = len(idx)
        clusters[idx] = np.arange(k)
        if cluster and k > 1:
            P = np.stack([cands[i].labels for i in idx])
            KL = kl_divergence(P[:, None, :], P[None, :, :])              # KL[a, b] = D_KL(a || b)
            KL = 0.5 * (KL + KL.T)
            np.fill_diagonal(KL, 1.0)
            # at most five candidates, no two at distance 0: five clusters put each in its own
            # (the medoids would be all of them), whatever the Hausdorff distances
            if k > len(FINGERS) or not (KL > 0).all():
                H = directed_hausdorff_matrix([cands[i].path for i in idx], g.points)
                # eq. (7), symmetrized for the medoids; D_H as in hausdorff(): the smaller
                # direction
                D = KL + cfg.hausdorff_weight * np.minimum(H, H.T)
                np.fill_diagonal(D, 0.0)
                clusters[idx] = k_medoids(D, min(len(FINGERS), k))
        tips: dict[str, Fingertip] = {}
        info = {i: (name, share) for i, name, share in named}
        for cl in np.unique(clusters[idx]):
            members = [i for i in idx if clusters[i] == cl]
            best = max(members, key=lambda i: cands[i].geodesic)   # the farthest of the cluster
            c = cands[best]
            name, share = info[best]
            if name in tips and tips[name].geodesic >= c.geodesic:
                continue
            conf = share * min(max(c.geodesic / (cfg.expected_reach_m * self.scale), 0.0), 1.0)
            tips[name] = Fingertip(finger=name, position=g.points[c.vertex].copy(),
                                   pixel=g.pixels[c.vertex][::-1].astype(float),
                                   geodesic=c.geodesic, confidence=conf,
                                   path=g.pixels[c.path])
        return clusters, tips
