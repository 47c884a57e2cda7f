"""crjax's walks against the independent NumPy reference of tests/reference_walk.py (the
paper's rules, exact point-to-square distances, its own sampling of the JSON mixtures;
nothing of crjax imported).

Where the two may differ, by design:
- crjax tests a conservative clearance bound (a lattice of exact distances, the best of
  the four lattice vertices around a point, minus the distance to it, rounded down to
  byte codes) at sweep samples. The bound lies below the true clearance by at most twice
  the distance to the nearest lattice vertex (the distance is 1-Lipschitz): sqrt(2) x the
  lattice spacing (half a cell), 3.5 cm at 5 cm cells, plus one code unit (0.14 mm). So
  crjax may stop a move whose exact clearance stays within that SLACK of the radius; and
  between samples at most `sweep_spacing` apart an obstacle may graze the swept body by
  spacing^2 / (8 r) unnoticed (GRAZE, 1.7 mm). Outside that band the bump flags agree.
- A stopped move ends "before the first contact, bisection to 1 cm": the rules fix the
  stop point only to within the last centimetre before the contact. The reference stops
  5 mm before it; the comparisons below check crjax's stop against that rule, and the
  noisy statistics avoid what depends on it (see `test_noisy_walks_agree_statistically`).
"""
import math

import jax
import numpy as np
import pytest

import reference_walk as R
from crjax.config import AgentConfig, WalkConfig
from crjax.scene import make_scene
from crjax.sim import walk
from helpers import exact_clearance, room_scene_arrays

CELL = 0.05
RADIUS = 0.18
SLACK = math.sqrt(2) * (CELL / 2) + math.sqrt(2) * (CELL / 2) / 254
SPACING = AgentConfig().sweep_spacing
GRAZE = SPACING ** 2 / (8 * RADIUS)
RESOLUTION = AgentConfig().collision_resolution


@pytest.fixture(scope="module")
def room():
    scene = make_scene(room_scene_arrays(), cell=CELL)
    sa = R.scene_arrays(scene)
    return scene, R.Floor(sa["height"], sa["cell"], sa["origin"], sa["floor_clearance"]), sa


# ------------------------------------------------------------- the reference's geometry
def test_reference_geometry_against_brute_force(room):
    """The reference's closed forms against brute force (tests/helpers.py): exact
    clearance of points, least clearance along segments and their first contact."""
    _, floor, sa = room
    h = sa["height"]
    rng = np.random.default_rng(0)
    xy = rng.uniform(0.1, 3.1, (4000, 2))
    ij = np.floor(xy / CELL).astype(int)
    xy = xy[h[ij[:, 1], ij[:, 0]] <= 0.05]  # points outside obstacles
    cell = sa["cell"]  # the scene's float32 cell size
    brute = np.minimum(exact_clearance(h, cell, (0, 0), xy, window=8), 0.3)
    np.testing.assert_allclose(floor.clearance(xy, reach=0.3), brute, atol=1e-12)
    p0 = xy[brute >= RADIUS][:600]
    yaw = rng.uniform(-np.pi, np.pi, len(p0))
    length = rng.uniform(0, 0.3, len(p0))
    d = np.c_[np.cos(yaw), np.sin(yaw)] * length[:, None]
    contact, margin = floor.sweep(p0, d, RADIUS)
    fr = np.linspace(0, 1, 301)  # samples at most 1 mm apart
    pts = p0[:, None] + fr[None, :, None] * d[:, None]
    cl = exact_clearance(h, cell, (0, 0), pts.reshape(-1, 2), window=6).reshape(len(p0), -1)
    # the least clearance lies between the samples' least and that minus half their spacing
    least = np.minimum(cl.min(1) - RADIUS, 0.02)
    assert np.all(margin <= least + 1e-12) and np.all(margin >= least - 0.0005 * length - 1e-12)
    blocked = (cl < RADIUS).any(1)
    near = np.abs(least) < 0.0005  # a graze between two samples
    assert np.array_equal(np.isfinite(contact)[~near], blocked[~near])
    assert 100 < blocked.sum() < len(p0) - 100
    first = fr[np.argmax(cl < RADIUS, 1)][blocked]
    assert np.all(first >= contact[blocked])
    assert np.all((first - contact[blocked]) * length[blocked] <= 0.001)
    at = p0[blocked] + contact[blocked, None] * d[blocked]
    np.testing.assert_allclose(exact_clearance(h, cell, (0, 0), at, window=6), RADIUS, atol=1e-12)


# --------------------------------------------------------------------- without noise
def test_noiseless_walks_step_for_step(room):
    """Noise off, the same start poses and policy uniforms: the reference runs its own
    policy, motion, exact collision test and dead reckoning beside crjax's walks.

    Compared exactly at every step: the action (forward / left / right by the uniforms,
    turn around after a bump) and the bump flag, except where the exact clearance margin
    of the move lies in the band (-GRAZE, SLACK) (there crjax's verdict is taken, and
    such steps must be under 1 % of the forward moves). Poses: a free step to 1e-5 m and
    1e-5 rad (float32 rounding, accumulated along the walk); a stopped move must end on
    its segment, before the exact first contact, with the exact clearance along the next
    RESOLUTION (1 cm) of its path within SLACK of the radius (the bisection's blocked end
    lies there); the reference then continues from crjax's stop point, since the rules
    fix the stop only to that centimetre. Dead-reckoned estimates to 1e-4 m."""
    scene, floor, _ = room
    n, steps = 256, 200
    cfg = WalkConfig(steps=steps, walks_per_scene=n, agent=AgentConfig(noise="none"))
    key = jax.random.key(5)
    tr = walk.rollout(key, scene, cfg)
    u = np.asarray(walk.policy_uniforms(key, steps, [0], np.arange(n)))[0, :, :, 0]
    pose_c = np.asarray(tr.pose, np.float64)
    next_c = np.concatenate([pose_c[:, 1:], np.asarray(tr.final_pose, np.float64)[:, None]], 1)
    est_c = np.concatenate([np.asarray(tr.est_pose, np.float64),
                            np.asarray(tr.final_est_pose, np.float64)[:, None]], 1)
    act_c, bump_c = np.asarray(tr.action), np.asarray(tr.collided)
    cmd = R.commanded()

    pose = pose_c[:, 0].copy()
    est = pose.copy()
    bumped = np.zeros(n, bool)
    gaps, band = [], []
    worst = np.zeros(3)  # largest position, heading and estimate differences seen
    for t in range(steps + 1):
        # poses and dead-reckoned estimates at the start of step t (t = steps: the end)
        want = next_c[:, t - 1] if t == steps else pose_c[:, t]
        worst = np.maximum(worst, [np.abs(pose[:, :2] - want[:, :2]).max(),
                                   np.abs(R.wrap(pose[:, 2] - want[:, 2])).max(),
                                   np.abs(est[:, :2] - est_c[:, t, :2]).max()])
        np.testing.assert_allclose(pose[:, :2], want[:, :2], atol=1e-5, rtol=0)
        assert np.abs(R.wrap(pose[:, 2] - want[:, 2])).max() < 1e-5
        np.testing.assert_allclose(est[:, :2], est_c[:, t, :2], atol=1e-4, rtol=0)
        assert np.abs(R.wrap(est[:, 2] - est_c[:, t, 2])).max() < 1e-5
        if t == steps:
            break
        action = R.policy(u[:, t], bumped)
        np.testing.assert_array_equal(action, act_c[:, t])
        new, stopped, info = R.execute(floor, pose, cmd[action], RADIUS)
        bump = stopped & (action == R.FORWARD)
        differ = bump != bump_c[:, t]
        m = info["margin"][differ]
        assert np.all((m > -GRAZE - 1e-5) & (m < SLACK + 1e-5)), (t, m)
        band += list(m)
        bump = bump_c[:, t]  # inside the band: crjax's verdict
        # crjax's stop points: on the segment, before the exact contact, the blocked end
        # of the bisection's last bracket near it
        s = np.flatnonzero(bump)
        p0, p1 = pose[s, :2], next_c[s, t, :2]
        target = R.compose(pose[s], cmd[action[s]])[:, :2]
        length = info["length"][s]
        unit = (target - p0) / length[:, None]
        travelled = np.einsum("ij,ij->i", p1 - p0, unit)
        side = unit[:, 0] * (p1 - p0)[:, 1] - unit[:, 1] * (p1 - p0)[:, 0]
        assert np.abs(side).max(initial=0) < 1e-5
        contact = np.minimum(info["contact"][s], 1.0) * length
        assert np.all(travelled <= contact + 1e-5)
        ahead = np.minimum(RESOLUTION, length - travelled)
        _, m_ahead = floor.sweep(p1, unit * ahead[:, None], RADIUS)
        assert np.all(m_ahead < SLACK), m_ahead.max()
        assert np.all(np.abs(R.wrap(next_c[s, t, 2] - new[s, 2])) < 1e-5)
        gaps += list(contact - travelled)
        new[s] = next_c[s, t]
        # a move the reference stopped within GRAZE of a contact and crjax did not
        g = np.flatnonzero(stopped & ~bump & (action == R.FORWARD))
        new[g] = next_c[g, t]
        pose = new
        moved = np.where(bump, 0.0, 1.0)
        est = R.compose(est, cmd[action] * np.stack([moved, moved, np.ones(n)], 1))
        bumped = bump
    gaps = np.array(gaps)
    print(f"{n * steps} steps, {len(gaps)} bumps (gap to the exact contact: median "
          f"{1000 * np.median(gaps):.2f} mm, mean {1000 * gaps.mean():.2f} mm), {len(band)} bump "
          f"flags differing in the band, margins up to {1000 * max(band, default=0):.2f} mm; "
          f"largest differences: position {worst[0]:.1e} m, heading {worst[1]:.1e} rad, "
          f"estimate {worst[2]:.1e} m")
    assert len(gaps) > 2000 and len(band) < 0.01 * (act_c == R.FORWARD).sum()
    assert np.median(gaps) < RESOLUTION


# ------------------------------------------------------------------------ with noise
def _motions(pose, final, action, cmd):
    """Per step (N, T, 3): forward and left displacement in the step's start frame and
    the heading change, unwrapped around the commanded turn."""
    nxt = np.concatenate([pose[:, 1:], final[:, None]], 1)
    m = R.relative(pose.reshape(-1, 3), nxt.reshape(-1, 3), cmd[action.reshape(-1), 2])
    return m.reshape(pose.shape)


def _z(a, b):
    """(difference of the means of the batch statistics a, b (B, ...)) / its standard
    error from the batches' spread."""
    se = np.sqrt(a.var(0, ddof=1) / len(a) + b.var(0, ddof=1) / len(b))
    return (a.mean(0) - b.mean(0)) / se


OPEN = RADIUS + 0.35  # clearance beyond which no motion (all shorter than 0.35 m) can touch


def walk_statistics(floor, pose, final, action, bump, batches):
    """Per batch of walks (B, ...): the bump rate, and per action the mean and variance
    of the heading change, of the translation on open floor (start clearance > OPEN),
    and the mean translation of all forward moves. Also counts of bumps and open steps."""
    cmd = R.commanded()
    m = _motions(pose, final, action, cmd)
    open_ = floor.clearance(pose[..., :2].reshape(-1, 2), reach=0.55).reshape(action.shape) > OPEN
    groups = np.array_split(np.arange(len(action)), batches)
    st = {"bump rate": (np.array([bump[g].mean() for g in groups]),)}

    def moments(name, rows):
        st[name] = (np.array([x.mean(0) for x in rows]), np.array([x.var(0) for x in rows]))

    for a, name in enumerate(("forward", "left", "right", "around")):
        sel = [action[g] == a for g in groups]
        moments(f"{name} heading change", [m[g][s][:, 2] for g, s in zip(groups, sel, strict=True)])
        if name != "around":  # turn arounds follow bumps: never on open floor
            moments(f"{name} translation on open floor",
                    [m[g][s & open_[g]][:, :2] for g, s in zip(groups, sel, strict=True)])
    st["forward translation, all (stopped ones too)"] = (
        np.array([m[g][action[g] == 0][:, :2].mean(0) for g in groups]),)
    counts = {"bumps": int(bump.sum()), "open forward": int(((action == 0) & open_).sum())}
    return st, counts


def noisy_comparison(scene, floor, params=None, n=512, steps=100, batches=32, seed=11):
    """z scores (difference / standard error of the difference, from the spread over
    `batches` batches of walks) of `walk_statistics` between crjax's noisy walks and the
    reference's from the same start poses; and crjax's counts. params: crjax's walk
    parameters (None: the config's)."""
    cfg = WalkConfig(steps=steps, walks_per_scene=n)
    tr = walk.rollout(jax.random.key(seed), scene, cfg, params=params)
    sa = R.scene_arrays(scene)
    ref = R.reference_walks(sa["height"], sa["cell"], sa["origin"], np.asarray(tr.pose[:, 0]),
                            steps, floor_clearance=sa["floor_clearance"],
                            rng=np.random.default_rng(seed))
    ours, counts = walk_statistics(floor, np.asarray(tr.pose, np.float64),
                                   np.asarray(tr.final_pose, np.float64), np.asarray(tr.action),
                                   np.asarray(tr.collided), batches)
    theirs, _ = walk_statistics(floor, ref["pose"], ref["final_pose"], ref["action"],
                                ref["collided"], batches)
    z = {}
    for k, a in ours.items():
        # some statistics have a mean alone ("bump rate"): no variance to compare
        for what, x, y in zip(("mean", "variance"), a, theirs[k], strict=False):
            z[f"{k} {what}"] = _z(x, y)
    return z, counts


def test_noisy_walks_agree_statistically(room):
    """Noise on ('ans'), crjax against the reference from the same start poses (512
    walks x 100 steps each): per action the mean and variance of the heading change
    (the rotation is always executed), of the translation where no contact is possible
    (more than 0.35 m of clearance to spare, so the motion is the noise sample), the mean
    forward translation of all forward moves (stopped ones included), and the bump rate;
    each |difference| below 4 standard errors of the difference (from the spread over 32
    batches of 16 walks). Not compared: the translation of turns next to obstacles, which
    depends on how far before the contact a stopped move ended (the rules say only
    'within 1 cm': the reference's turn-around mean lateral shift goes from 11.7 to 15.4
    mm as its stop goes from 0.5 to 10 mm before the contact; crjax's is 13.3 mm)."""
    scene, floor, _ = room
    z, counts = noisy_comparison(scene, floor)
    print(counts)
    for k, v in z.items():
        print(f"{k}: z = {np.round(v, 2)}")
    assert counts["bumps"] > 3000 and counts["open forward"] > 1500
    bad = {k: v for k, v in z.items() if np.any(np.abs(v) >= 4)}
    assert not bad, bad
