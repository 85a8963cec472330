"""SE(3) particle filter over the object pose, weighted by how well the contacts fit the object surface.

Each particle is an object-to-base pose (R, t). An observation is the set of active tactile
points (contacts) in the base frame, plus free-space probes: pad units that read nothing
(the object surface must not be there) and points just behind pressed units (inside the
finger, where the object cannot be). Instead of moving the object model per particle we
move the few contacts into each particle's object frame and read the cached distance grid,
which is what makes 2,000 particles x 64 contacts fit in a few milliseconds.

The weights are tempered and normalized by the number of contacts, so the sharpness of
the likelihood does not grow with contact area, and computed relative to the best particle
so the exponential never underflows. With zero contacts the filter only predicts (coasts).
The estimate is reported as clusters of particles (modes), never as a mean across modes.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from vitac_hw.pose.field import DistanceField
from vitac_hw.pose.kernels import as_points, capped_sq_mean, grid_maps, sink_sq_sum, turn_about
from vitac_hw.pose.symmetry import Symmetry


@dataclass(frozen=True)
class FilterConfig:
    """Tuning of the tracker; the defaults are the ones the benchmark reports."""

    particles: int = 2000
    sigma_mm: float = 0.7            # contact-to-surface distance that costs one unit
    temper: float = 6.0              # effective independent contacts per update (likelihood sharpness)
    cap_mm: float = 4.0              # a contact farther than this counts as an outlier, no worse
    free_margin_mm: float = 0.4      # object may sink this far into a pad unit that reads nothing
    free_weight: float = 1.0
    behind_mm: float = 2.0           # depth behind a pressed unit that must be outside the object
    motion_trans_mm: float = 0.4     # diffusion per update on top of the gripper motion
    motion_rot_deg: float = 0.6
    motion_pivot_deg: float = 3.0    # extra turn about the closing axis (in-hand pivoting), when given
    rough_trans_mm: float = 0.25     # roughening after resampling
    rough_rot_deg: float = 0.5
    mode_trans_mm: float = 4.0       # particles within this of a mode's seed belong to it ...
    mode_rot_deg: float = 8.0        # ... and within this rotation
    mode_min_weight: float = 0.02    # modes lighter than this are not reported
    mode_shifts: int = 3             # times a mode's gates are re-centred on its members' mean


@dataclass(frozen=True)
class Mode:
    """One cluster of the posterior: its pose, its share of the weight and its spread."""

    pose: np.ndarray        # (4, 4) object-to-base
    weight: float
    spread_mm: float        # weighted RMS distance of its particles' object centres from the mode's
    spread_deg: float       # weighted RMS rotation from the mode's


@dataclass(frozen=True)
class Observation:
    """Everything one update needs, in the base frame (mm)."""

    contacts: np.ndarray                                               # (M, 3) pressed units
    free: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (K, 3) units that read nothing
    behind: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # (B, 3) inside the finger


def systematic_resample(weights: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices drawn by systematic resampling (one uniform offset, N evenly spaced positions).

    The cumulative sum is forced to end at exactly 1 and the indices are clipped, because rounding
    can push both the sum below 1 and the last position up to 1.0 (filterpy 2.0 guards neither).
    """
    w = np.asarray(weights, float)
    n = w.size
    cumulative = np.cumsum(w / w.sum())
    cumulative[-1] = 1.0
    positions = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(cumulative, positions, side="right"), n - 1)


def random_rotations(n: int, sigma_deg: float, rng: np.random.Generator) -> np.ndarray:
    """(n, 3, 3) rotations with isotropic Gaussian rotation vectors of ``sigma_deg`` per axis."""
    return Rotation.from_rotvec(rng.normal(0.0, np.radians(sigma_deg), (n, 3))).as_matrix()


class ParticleFilter:
    """Tracks one object's pose from tactile contacts; see the module docstring."""

    def __init__(self, field: DistanceField, centre: np.ndarray, config: FilterConfig | None = None,
                 seed: int = 0, symmetry: Symmetry | None = None) -> None:
        self.field = field
        self.config = config or FilterConfig()
        self.centre = np.asarray(centre, float)        # object-frame point whose position modes are compared by
        # Poses a symmetry maps onto each other are one mode; ``centre`` must lie on its axis.
        self.symmetry = symmetry if symmetry is not None and not symmetry.trivial else None
        self._turns = self.symmetry.turns() if self.symmetry is not None else np.eye(3)[None]
        self.rng = np.random.default_rng(seed)
        n = self.config.particles
        self.R = np.tile(np.eye(3), (n, 1, 1))
        self.t = np.zeros((n, 3))
        self.weights = np.full(n, 1.0 / n)
        self.updates = 0

    def initialize(self, mean_pose: np.ndarray, trans_sigma_mm: float, rot_sigma_deg: float,
                   pivot: np.ndarray | None = None) -> None:
        """Spread particles around a prior pose: Gaussian rotation vectors about ``pivot`` (base frame;
        default the object centre), then Gaussian translations.

        The pivot should be where the grasp's uncertainty turns about, the middle of the pads: a
        grasp that lands turned by a few degrees turns about the fingers, not about the object's
        centre, which on a long part lies far from them.
        """
        n = self.config.particles
        mean = np.asarray(mean_pose, float)
        c_world = mean[:3, :3] @ self.centre + mean[:3, 3]
        p = c_world if pivot is None else np.asarray(pivot, float)
        dr = random_rotations(n, rot_sigma_deg, self.rng)
        self.R = dr @ mean[:3, :3]
        self.t = np.einsum("nij,j->ni", dr, mean[:3, 3] - p) + p + self.rng.normal(0.0, trans_sigma_mm, (n, 3))
        self.weights = np.full(n, 1.0 / n)

    def predict(self, delta: np.ndarray, pivot: np.ndarray, pivot_axis: np.ndarray | None = None) -> None:
        """Apply the gripper's motion ``delta`` (base-frame 4x4), then diffuse about ``pivot`` (the grasp).

        ``pivot_axis`` (the closing axis) gets extra rotation noise: a pinch grasp lets the object turn
        about it far more easily than about any other axis.
        """
        c = self.config
        d = np.asarray(delta, float)
        self.R = d[:3, :3] @ self.R
        self.t = self.t @ d[:3, :3].T + d[:3, 3]
        axis = None if pivot_axis is None else (np.asarray(pivot_axis, float), c.motion_pivot_deg)
        self._jitter(c.motion_trans_mm, c.motion_rot_deg, np.asarray(pivot, float), axis)

    def _jitter(self, trans_mm: float, rot_deg: float, pivot: np.ndarray,
                axis: tuple[np.ndarray, float] | None = None) -> None:
        n = len(self.t)
        rotvec = self.rng.normal(0.0, np.radians(rot_deg), (n, 3))
        if axis is not None:
            rotvec += np.outer(self.rng.normal(0.0, np.radians(axis[1]), n), axis[0])
        self.R, self.t = np.ascontiguousarray(self.R, float), np.ascontiguousarray(self.t, float)
        turn_about(self.R, self.t, rotvec, np.asarray(pivot, float), self.rng.normal(0.0, trans_mm, (n, 3)))

    def costs(self, obs: Observation) -> np.ndarray:
        """Per-particle cost: mean capped squared contact distance plus free-space penalties, in sigma^2.

        Runs in the compiled kernels (``kernels.py``): contacts trilinear, probes at the nearest node.
        """
        c = self.config
        s2 = c.sigma_mm**2
        f = self.field
        a, b = grid_maps(f.grid_rotations(self.R), self.t, f.origin.astype(np.float64), f.spacing)
        cost = capped_sq_mean(a, b, as_points(obs.contacts), f.values, c.cap_mm**2) / s2
        if f.signed and len(obs.free) + len(obs.behind):
            nf, nb = len(obs.free), len(obs.behind)
            probes = as_points(np.vstack([np.reshape(obs.free, (-1, 3)), np.reshape(obs.behind, (-1, 3))]))
            margins = np.r_[np.full(nf, c.free_margin_mm), np.zeros(nb)]
            weights = np.r_[np.full(nf, 1.0 / max(nf, 1)), np.full(nb, 1.0 / max(nb, 1))] * (c.free_weight / s2)
            cost += sink_sq_sum(a, b, probes, margins, weights, f.values)
        return cost

    def update(self, obs: Observation) -> bool:
        """Weight the particles by one observation; resample (with roughening) when ESS < N/2.

        Returns False when there were no contacts and the filter coasted.
        """
        if len(obs.contacts) == 0:
            return False
        cost = self.costs(obs)
        logw = np.log(np.maximum(self.weights, 1e-300)) - self.config.temper * (cost - cost.min())
        w = np.exp(logw - logw.max())
        self.weights = w / w.sum()
        self.updates += 1
        if self.ess() < 0.5 * len(w):
            self._resample(np.asarray(obs.contacts, float).mean(axis=0))
        return True

    def ess(self) -> float:
        """Effective sample size of the current weights."""
        return float(1.0 / np.sum(self.weights**2))

    def _resample(self, pivot: np.ndarray) -> None:
        idx = systematic_resample(self.weights, self.rng)
        self.R, self.t = self.R[idx], self.t[idx]
        self.weights = np.full(len(idx), 1.0 / len(idx))
        self._jitter(self.config.rough_trans_mm, self.config.rough_rot_deg, pivot)

    def modes(self, max_modes: int = 8) -> list[Mode]:
        """Clusters of the weighted particles, heaviest first (greedy: seed at the heaviest unassigned).

        Never empty: a posterior too spread for any cluster to reach ``mode_min_weight`` still
        reports its heaviest one, whose small weight and large spread say how little is known.
        """
        c = self.config
        centres = self.R @ self.centre + self.t
        free = np.ones(len(self.t), bool)
        found = []
        cos_lim = np.cos(np.radians(c.mode_rot_deg))
        for _ in range(4 * max_modes):
            if not free.any():
                break
            cand = np.flatnonzero(free)
            s = cand[np.argmax(self.weights[cand])]
            ref_c, ref_r = centres[s], self.R[s]
            members = cand[:0]                     # the seed is always its own first member
            for _ in range(c.mode_shifts + 1):     # mean shift: the gates move to their members' mean
                near = np.linalg.norm(centres[cand] - ref_c, axis=1) <= c.mode_trans_mm
                aligned = self._aligned(self.R[cand], ref_r)
                cos = (np.einsum("nij,ij->n", aligned, ref_r) - 1.0) / 2.0
                keep = near & (cos >= cos_lim)
                if not keep.any() or np.array_equal(cand[keep], members):
                    break
                members, mode = cand[keep], self._mode_of(cand[keep], aligned[keep], centres)
                ref_c, ref_r = mode.pose[:3, :3] @ self.centre + mode.pose[:3, 3], mode.pose[:3, :3]
            free[members] = False
            found.append(mode)
        found.sort(key=lambda m: -m.weight)
        # Light modes are noise, but a very spread posterior still reports its heaviest cluster.
        return [m for k, m in enumerate(found[:max_modes]) if k == 0 or m.weight >= c.mode_min_weight]

    def _aligned(self, R: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """Each rotation turned by the symmetry turn that brings it closest to ``ref`` (itself without one)."""
        sym = self.symmetry
        if sym is None:
            return R
        if sym.continuous:              # the twist about the axis of R^T ref, taken off
            q = Rotation.from_matrix(np.einsum("nji,jk->nik", R, ref)).as_quat()
            twist = 2.0 * np.arctan2(q[:, :3] @ sym.axis, q[:, 3])
            return R @ Rotation.from_rotvec(np.outer(twist, sym.axis)).as_matrix()
        turns = self._turns
        cos = np.einsum("nij,kjl,il->nk", R, turns, ref)                    # tr(R S_k ref^T) per turn
        return R @ turns[np.argmax(cos, axis=1)]

    def _mode_of(self, members: np.ndarray, rotations: np.ndarray, centres: np.ndarray) -> Mode:
        w = self.weights[members]
        total = float(w.sum())
        w = w / total
        centre = w @ centres[members]
        u, _, vt = np.linalg.svd(np.einsum("n,nij->ij", w, rotations))
        rot = u @ np.diag([1.0, 1.0, np.linalg.det(u @ vt)]) @ vt             # chordal mean rotation
        pose = np.eye(4)
        pose[:3, :3] = rot
        pose[:3, 3] = centre - rot @ self.centre
        spread = float(np.sqrt(w @ np.sum((centres[members] - centre) ** 2, axis=1)))
        cos = np.clip((np.einsum("nij,ij->n", rotations, rot) - 1.0) / 2.0, -1.0, 1.0)
        spread_deg = float(np.degrees(np.sqrt(w @ np.arccos(cos) ** 2)))
        return Mode(pose, total, spread, spread_deg)
