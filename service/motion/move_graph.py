"""Move features and the move graph (seed §4.2.3, "Moves Graph Construction").

Each move of the vocabulary is performed once in physics; `move_features` turns that
performance into the seed's Laban-inspired features (velocity profile, energy, space
usage, locomotion, active body parts). `build_move_graph` joins two moves when they are
close on any one feature, so that a choreography walking the graph changes one aspect
of the dance at a time.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import scipy.spatial
import trimesh
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

PROFILE_SAMPLES = 32
LOCOMOTION = ("forward", "backward", "still")
TIERS = ("calm", "lively", "bold")  # energy tiers of a move, calmest first (service.dance.energy)
GRAPH_FEATURES = ("profile", "energy", "space", "locomotion", "body")


@dataclass
class MoveFeatures:
    """What one performance of a move looks like to the choreographer."""

    velocity_profile: np.ndarray  # (T,) mean joint angular speed over one performance, resampled
    energy: float  # area under the velocity profile (rad)
    space_area: float  # surface area of the convex hull of the body's points (m^2)
    space_volume: float  # volume of that hull (m^3); 0 for a flat performance
    locomotion: str  # "forward" | "backward" | "still"
    active_dofs: np.ndarray  # (d,) bool
    tier: str = "calm"  # its energy tier (`TIERS`), set from the vocabulary's tiers

    def __post_init__(self):
        self.velocity_profile = np.asarray(self.velocity_profile, dtype=float)
        self.active_dofs = np.asarray(self.active_dofs, dtype=bool)
        self.energy = float(self.energy)
        self.space_area = float(self.space_area)
        self.space_volume = float(self.space_volume)
        if self.locomotion not in LOCOMOTION:
            raise ValueError(f"locomotion must be one of {LOCOMOTION}, got {self.locomotion!r}")
        if self.tier not in TIERS:
            raise ValueError(f"tier must be one of {TIERS}, got {self.tier!r}")

    def to_dict(self) -> dict:
        return {
            "velocity_profile": self.velocity_profile.tolist(),
            "energy": self.energy,
            "space_area": self.space_area,
            "space_volume": self.space_volume,
            "locomotion": self.locomotion,
            "active_dofs": self.active_dofs.tolist(),
            **({} if self.tier == "calm" else {"tier": self.tier}),
        }

    @classmethod
    def from_dict(cls, d: dict) -> MoveFeatures:
        return cls(**{k: d[k] for k in ("velocity_profile", "energy", "space_area", "space_volume",
                                        "locomotion", "active_dofs")}, tier=d.get("tier", "calm"))


def velocity_profile(joint_velocities: np.ndarray, joints: list[slice] | None = None) -> np.ndarray:
    """(T,) mean over joints of each joint's angular speed (L2 norm over its DOFs).

    `joints` groups DOF columns into joints (e.g. `Character.dof_slices`, so a spherical
    joint's three rates make one angular velocity); by default every DOF is its own joint.
    """
    v = np.asarray(joint_velocities, dtype=float)
    if joints is None:
        return np.abs(v).mean(axis=1)
    return np.stack([np.linalg.norm(v[:, s], axis=1) for s in joints], axis=1).mean(axis=1)


def resample(signal: np.ndarray, n: int) -> np.ndarray:
    """Linearly resample a 1-D signal to n samples spanning the same time."""
    signal = np.asarray(signal, dtype=float)
    if len(signal) == n:
        return signal.copy()
    if len(signal) == 1:
        return np.full(n, signal[0])
    return np.interp(np.linspace(0, 1, n), np.linspace(0, 1, len(signal)), signal)


def hull_area_volume(points: np.ndarray, flat_tol: float = 1e-6) -> tuple[float, float]:
    """Surface area and volume of the convex hull of (N, 3) points, by trimesh.

    A performance can be flat: a salamander swaying its spine keeps every link at the
    same height, so its points span a plane and have no 3-D hull. Then the volume is 0
    and the area is twice the area of the 2-D hull of the points in their own plane
    (found by PCA; for a salamander, the ground plane) — the surface a hull tends to as
    it flattens, so nearly flat and flat moves compare smoothly. Collinear or single
    points give (0, 0).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) < 3:
        return 0.0, 0.0
    centred = pts - pts.mean(axis=0)
    _, s, axes = np.linalg.svd(centred, full_matrices=False)
    if s[0] <= 1e-12:
        return 0.0, 0.0
    if len(pts) >= 4 and s[2] > flat_tol * s[0]:
        try:
            hull = trimesh.convex.convex_hull(pts)
            if hull.volume > 0:
                return float(hull.area), float(hull.volume)
        except Exception:  # qhull rejects nearly flat sets; fall through to the planar hull
            pass
    if s[1] <= flat_tol * s[0]:
        return 0.0, 0.0
    planar = centred @ axes[:2].T
    try:
        return 2.0 * float(scipy.spatial.ConvexHull(planar).volume), 0.0
    except scipy.spatial.QhullError:
        return 0.0, 0.0


def locomotion(root_positions: np.ndarray, forward: np.ndarray, body_length: float,
               still_threshold: float = 0.1) -> str:
    """Whether the root ends ahead of, behind or near its start along the initial heading.

    Near means within `still_threshold` body lengths, so the rule suits any character size.
    """
    root = np.asarray(root_positions, dtype=float)
    heading = np.asarray(forward, dtype=float).copy()
    heading[2] = 0.0
    norm = np.linalg.norm(heading)
    if norm < 1e-9:
        raise ValueError("forward must have a horizontal component")
    travel = float((root[-1] - root[0]) @ (heading / norm))
    if abs(travel) <= still_threshold * max(body_length, 1e-9):
        return "still"
    return "forward" if travel > 0 else "backward"


def move_features(joint_velocities, link_positions, root_positions, forward, dt, active_dofs,
                  still_threshold: float = 0.1, joints: list[slice] | None = None,
                  samples: int = PROFILE_SAMPLES) -> MoveFeatures:
    """Features of one performance of a move.

    Parameters
    ----------
    joint_velocities : array_like
        (T, d) joint velocities (rad/s), T >= 2.
    link_positions : array_like
        (T, L, 3) link positions in the world (m).
    root_positions : array_like
        (T, 3) root positions (m).
    forward : array_like
        (3,) the character's heading at the start; it needs a horizontal component.
    dt : float
        The sample period (s).
    active_dofs : array_like
        (d,) bool, `service.motion.moves.active_dofs` of the move.
    still_threshold : float
        In body lengths (see `locomotion`).
    joints : list of slice, optional
        Groups DOFs into joints (see `velocity_profile`).
    samples : int
        Points of the stored velocity profile, resampled so that moves of any duration compare.

    Returns
    -------
    MoveFeatures
        Velocity profile, energy (the area under the profile at the recorded rate, each
        sample standing for dt), space usage, locomotion and the active DOFs.

    Raises
    ------
    ValueError
        For arrays of the wrong shapes, a non-positive dt or non-finite values.
    """
    v = np.asarray(joint_velocities, dtype=float)
    links = np.asarray(link_positions, dtype=float)
    root = np.asarray(root_positions, dtype=float)
    act = np.asarray(active_dofs, dtype=bool)
    if v.ndim != 2 or len(v) < 2:
        raise ValueError(f"joint_velocities must be (T, d) with T >= 2, got shape {v.shape}")
    if links.ndim != 3 or links.shape[0] != len(v) or links.shape[2] != 3:
        raise ValueError(f"link_positions must be (T={len(v)}, L, 3), got shape {links.shape}")
    if root.shape != (len(v), 3):
        raise ValueError(f"root_positions must be (T={len(v)}, 3), got shape {root.shape}")
    if act.shape != (v.shape[1],):
        raise ValueError(f"active_dofs must be ({v.shape[1]},) like the DOF columns, got shape {act.shape}")
    if not dt > 0:
        raise ValueError(f"dt must be positive, got {dt}")
    if not (np.isfinite(v).all() and np.isfinite(links).all() and np.isfinite(root).all()):
        raise ValueError("the performance holds non-finite values (did the simulation blow up?)")
    profile = velocity_profile(v, joints)
    area, volume = hull_area_volume(links.reshape(-1, 3))
    length = float(np.ptp(links[0], axis=0).max())
    return MoveFeatures(
        velocity_profile=resample(profile, samples),
        energy=float(profile.sum() * dt),
        space_area=area,
        space_volume=volume,
        locomotion=locomotion(root, forward, length, still_threshold),
        active_dofs=act,
    )


@dataclass
class MoveGraph:
    """Moves joined where they are alike; every move neighbours itself."""

    n: int
    neighbours: list[np.ndarray]  # sorted move indices, self included
    edge_features: dict[tuple[int, int], tuple[str, ...]] = field(default_factory=dict)  # (i < j) -> why

    def adjacency(self) -> np.ndarray:
        a = np.zeros((self.n, self.n), dtype=bool)
        for i, nb in enumerate(self.neighbours):
            a[i, nb] = True
        return a

    def features_of(self, i: int, j: int) -> tuple[str, ...]:
        """The features on which moves i and j are close ("self" for i == j, () if not joined)."""
        if i == j:
            return ("self",)
        return self.edge_features.get((min(i, j), max(i, j)), ())

    def to_dict(self) -> dict:
        return {
            "n": self.n,
            "neighbours": [nb.tolist() for nb in self.neighbours],
            "edges": [[i, j, list(f)] for (i, j), f in sorted(self.edge_features.items())],
        }

    @classmethod
    def from_dict(cls, d: dict) -> MoveGraph:
        return cls(
            n=int(d["n"]),
            neighbours=[np.asarray(nb, dtype=int) for nb in d["neighbours"]],
            edge_features={(int(i), int(j)): tuple(f) for i, j, f in d["edges"]},
        )


def space_usage(features: list[MoveFeatures]) -> np.ndarray:
    """(Q,) space usage in [0, 1]: hull area and volume, each over the vocabulary's largest.

    Volume is left out when every move is (nearly) flat, where it only measures noise.
    """
    area = np.array([f.space_area for f in features])
    volume = np.array([f.space_volume for f in features])
    a = area / area.max() if area.max() > 0 else np.zeros_like(area)
    if area.max() > 0 and volume.max() > 1e-6 * area.max() ** 1.5:
        return 0.5 * (a + volume / volume.max())
    return a


def body_distance(features: list[MoveFeatures]) -> np.ndarray:
    """(Q, Q) Jaccard distance between the moves' sets of active DOFs (0 between two still moves)."""
    dims = {len(f.active_dofs) for f in features}
    if len(dims) > 1:
        raise ValueError(f"moves have different DOF counts: {sorted(dims)}")
    act = np.stack([f.active_dofs for f in features]).astype(float)
    both = np.einsum("id,jd->ij", act, act)  # not BLAS: its threads stall on a busy machine for this small product
    union = act.sum(1)[:, None] + act.sum(1)[None, :] - both
    return np.where(union > 0, 1.0 - both / np.maximum(union, 1), 0.0)


def feature_distances(features: list[MoveFeatures]) -> dict[str, np.ndarray]:
    """(Q, Q) distance between moves on each graph feature."""
    n = max(len(f.velocity_profile) for f in features)
    profiles = np.stack([resample(f.velocity_profile, n) for f in features])
    energy = np.array([f.energy for f in features])
    space = space_usage(features)
    loco = np.array([LOCOMOTION.index(f.locomotion) for f in features])
    return {
        "profile": scipy.spatial.distance.cdist(profiles, profiles),
        "energy": np.abs(energy[:, None] - energy[None, :]),
        "space": np.abs(space[:, None] - space[None, :]),
        "locomotion": (loco[:, None] != loco[None, :]).astype(float),
        "body": body_distance(features),
    }


def build_move_graph(features: list[MoveFeatures], k: int = 4, quantile: float | None = None,
                     on: tuple[str, ...] = GRAPH_FEATURES) -> MoveGraph:
    """Join each move to its k nearest moves on each feature in `on` (seed: close on ANY feature).

    Nearest ties are broken by the sum of all feature distances, each over its mean, then
    by index, so a categorical feature (locomotion) picks the most alike moves of the same
    kind and joins nothing across kinds. Components left apart are bridged by their
    closest pair overall (edge feature "bridge"), so every move can reach every other.

    Parameters
    ----------
    features : list of MoveFeatures
        One per move of the vocabulary, all of the same DOF count.
    k : int
        Nearest moves joined per feature, at least 1.
    quantile : float, optional
        In (0, 1): pairs closer than this quantile of a feature's distances are joined too.
    on : tuple of str
        The features to join on, a non-empty subset of `GRAPH_FEATURES`.

    Returns
    -------
    MoveGraph
        Every move's neighbours (itself included) and, per edge, the features that joined it.

    Raises
    ------
    ValueError
        For an empty vocabulary or bad `k`, `quantile` or `on`.
    """
    if len(features) == 0:
        raise ValueError("the move vocabulary is empty")
    unknown = set(on) - set(GRAPH_FEATURES)
    if unknown or not on:
        raise ValueError(f"graph features must be a non-empty subset of {GRAPH_FEATURES}, got {on}")
    if k < 1:
        raise ValueError(f"k must be at least 1, got {k}")
    if quantile is not None and not 0 < quantile < 1:
        raise ValueError(f"quantile must lie in (0, 1), got {quantile}")
    n = len(features)
    dist = feature_distances(features)
    off = ~np.eye(n, dtype=bool)
    combined = sum(d / (d[off].mean() or 1.0) for d in (dist[f] for f in GRAPH_FEATURES)) if n > 1 else np.zeros((1, 1))
    why: dict[tuple[int, int], set[str]] = {}

    def join(i, j, name):
        if i != j:
            why.setdefault((min(i, j), max(i, j)), set()).add(name)

    idx = np.broadcast_to(np.arange(n), (n, n))
    for name in on:
        d = np.where(off, dist[name], np.inf)
        order = np.lexsort((idx, combined, d), axis=-1)[:, : min(k, n - 1)]
        for i, row in enumerate(order):
            for j in row:
                if name != "locomotion" or d[i, j] == 0:
                    join(i, int(j), name)
        if quantile is not None and n > 1:
            cut = np.quantile(dist[name][off], quantile)
            for i, j in zip(*np.nonzero(off & (dist[name] <= cut))):
                join(int(i), int(j), name)

    while True:
        a = np.eye(n, dtype=bool)
        for i, j in why:
            a[i, j] = a[j, i] = True
        count, label = connected_components(csr_matrix(a), directed=False)
        if count == 1:
            break
        inside = label == label[0]
        sub = np.where(inside[:, None] & ~inside[None, :], combined, np.inf)
        i, j = np.unravel_index(np.argmin(sub), sub.shape)
        join(int(i), int(j), "bridge")

    return MoveGraph(
        n=n,
        neighbours=[np.flatnonzero(row) for row in a],
        edge_features={e: tuple(sorted(f)) for e, f in sorted(why.items())},
    )
