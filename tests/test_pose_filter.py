"""Particle filter: the resampler against its known distribution, and recovery of a hidden pose."""

import numpy as np
import pytest
from scipy import stats
from scipy.spatial.transform import Rotation

from vitac_hw.pose.field import build_field
from vitac_hw.pose.filter import FilterConfig, Observation, ParticleFilter, systematic_resample
from vitac_hw.pose.metrics import add_s, rotation_error_deg
from vitac_hw.pose.objects import hex_key


def test_systematic_resampling_follows_the_weights():
    rng = np.random.default_rng(0)
    w = rng.dirichlet(np.full(40, 0.7))
    n_draws = 200
    counts = np.zeros(40)
    for _ in range(n_draws):
        idx = systematic_resample(w, rng)
        assert idx.shape == (40,)
        counts += np.bincount(idx, minlength=40)
    expected = n_draws * 40 * w
    keep = expected > 5                                    # chi-square needs populated bins
    observed = np.append(counts[keep], counts[~keep].sum())
    expect = np.append(expected[keep], expected[~keep].sum())
    _, p = stats.chisquare(observed, expect)
    assert p > 0.001
    # Systematic resampling's defining property: each index is drawn floor(N w) or ceil(N w) times.
    idx = systematic_resample(w, rng)
    c = np.bincount(idx, minlength=40)
    assert np.all((c >= np.floor(40 * w) - 1e-9) & (c <= np.ceil(40 * w) + 1e-9))


def test_resampler_never_indexes_past_the_end():
    class Edge:                                             # offsets right at the top of [0, 1)
        def random(self):
            return 1.0 - 1e-16
    w = np.full(1000, 1.0 / 1000) * (1 - 1e-12)             # sums a hair below 1
    idx = systematic_resample(w, Edge())
    assert idx.max() < 1000 and idx.min() >= 0


@pytest.fixture(scope="module")
def key_and_field():
    key = hex_key()
    return key, build_field(key.mesh)                      # no disk cache: tests leave ~/.cache alone


def _pose(rotvec_deg, t) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    m[:3, 3] = t
    return m


def test_filter_recovers_a_hidden_pose_from_surface_contacts(key_and_field):
    key, field = key_and_field
    truth = _pose([10.0, -20.0, 35.0], [12.0, -4.0, 30.0])
    # Contacts: points on the two +-z flats near the bend (what two pads would feel), in the base frame.
    pts = key.surface_points(6000, seed=3)
    flat = (np.abs(np.abs(pts[:, 2]) - 2.5) < 1e-6) & (pts[:, 0] < 25) & (pts[:, 1] < 20)
    contacts = pts[flat][:: max(1, flat.sum() // 60)] @ truth[:3, :3].T + truth[:3, 3]
    prior = _pose([10.0 + 3, -20.0 - 3, 35.0 + 4], [14.0, -6.0, 31.0])
    pf = ParticleFilter(field, key.mesh.centroid, FilterConfig(particles=1500), seed=1)
    pf.initialize(prior, 3.0, 6.0)
    for _ in range(30):                                            # a static grasp: keep observing
        pf.predict(np.eye(4), contacts.mean(axis=0))
        pf.update(Observation(contacts))
    best = pf.modes()[0].pose
    ref = key.surface_points(800)
    assert add_s(best, truth, ref) < 1.0
    assert rotation_error_deg(best, truth) < 2.5


def test_zero_contacts_coast(key_and_field):
    key, field = key_and_field
    pf = ParticleFilter(field, key.mesh.centroid, FilterConfig(particles=200), seed=0)
    pf.initialize(np.eye(4), 2.0, 5.0)
    before = (pf.R.copy(), pf.t.copy(), pf.weights.copy())
    assert pf.update(Observation(np.zeros((0, 3)))) is False
    assert np.array_equal(pf.R, before[0]) and np.array_equal(pf.t, before[1])
    assert np.array_equal(pf.weights, before[2])
    assert pf.modes()                                           # still reports where it believes the object is


def test_free_space_penalty_rejects_poses_through_a_quiet_pad(key_and_field):
    key, field = key_and_field
    pf = ParticleFilter(field, key.mesh.centroid, FilterConfig(particles=2), seed=0)
    # Both poses put the bend on the contact and sink the key 1 mm into the pad plane z = 0;
    # the first lays the long arm along +x, over a unit at x = 20 that reads nothing.
    pf.R = np.stack([np.eye(3), Rotation.from_euler("z", 180, degrees=True).as_matrix()])
    pf.t = np.array([[0.0, 0.0, 1.5], [0.0, 0.0, 1.5]])
    contacts = np.array([[0.0, 0.0, 0.0]])
    quiet = np.array([[20.0, 0.0, 0.0]])
    with_free = pf.costs(Observation(contacts, quiet))
    without = pf.costs(Observation(contacts))
    assert without[0] == pytest.approx(without[1], abs=0.05)      # the contact alone cannot tell them apart
    assert with_free[0] - without[0] > 0.5                        # the arm through the quiet unit is penalized
    assert with_free[1] == pytest.approx(without[1], abs=1e-6)
    # Behind the pad (inside the finger) the object cannot be either.
    behind = pf.costs(Observation(contacts, behind=np.array([[0.0, 0.0, -0.5]])))
    assert (behind - without > 0.3).all()


def test_a_mode_is_where_its_particles_are_not_where_its_seed_fell():
    """After resampling every weight is equal, so a mode's seed is an arbitrary particle, often in the
    tail of the cloud. Gates around that seed alone cut the cloud off-centre and the mode's pose leans
    toward the seed by a degree or two (the peg's tilt: the medians of two runs on the same grasps
    differed by 1.7x). Re-centred on their members, the gates find the cloud's centre from any seed."""
    field = build_field(hex_key().mesh, margin=2.0)
    truth_r = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    truth_t = np.array([5.0, -2.0, 1.0])
    rot_err, trans_err = [], []
    for seed in range(10):
        rng = np.random.default_rng(seed)
        pf = ParticleFilter(field, np.zeros(3), FilterConfig(particles=2000), seed=0)
        pf.R = Rotation.from_rotvec(rng.normal(0.0, np.radians(3.0), (2000, 3))).as_matrix() @ truth_r
        pf.t = rng.normal(0.0, [3.0, 1.0, 1.0], (2000, 3)) + truth_t        # broad along x, like a slide
        best = pf.modes()[0]
        rot_err.append(rotation_error_deg(best.pose[:3, :3], truth_r))
        trans_err.append(np.linalg.norm(best.pose[:3, 3] - truth_t))
    # The mean of 2,000 draws of 3 deg lies within ~0.15 deg of the truth; seeded gates alone: up to 2.4 deg.
    assert max(rot_err) < 0.5, rot_err
    assert np.median(trans_err) < 0.8, trans_err
