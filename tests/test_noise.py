"""The noise models against their numbers in the JSON (src/crjax/data/noise_models.json).

The expected moments are computed here from the JSON: a mixture's mean sum_k w_k mu_k and
covariance sum_k w_k (Sigma_k + mu_k mu_k^T) - mean mean^T (the components read by
tests/reference_walk.py, which imports nothing of crjax), habitat-sim's truncated
normals by scipy from the truncation rule stated in the JSON's description. The samples
are the executed motions (and odometry errors) of `walk.rollout`'s own random words:
walks in an empty 20 m room, far from every wall (checked), so no motion is clipped and
each step's pose change is the noise model's sample. Every mean and covariance entry
must agree within 4 standard errors of the sample statistic (from the samples)."""
import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

import reference_walk as R
from crjax.config import AgentConfig, ConfigError, WalkConfig
from crjax.scene import make_scene
from crjax.sim import noise, walk
from crjax.sim.dynamics import walk_params

ROOM = 400  # cells of 5 cm: a 20 m x 20 m empty room
WALKS, STEPS = 3072, 32  # about 24 500 samples per action


def uniform_actions(u, state, params):
    """All four actions with probability 1/4 each (one uniform per step, as the random walk)."""
    return jnp.minimum(jnp.floor(u[0] * 4), 3).astype(jnp.int32)


@pytest.fixture(scope="module")
def room():
    return make_scene(np.zeros((ROOM, ROOM), np.float32), cell=0.05)


def rollout_samples(room, agent, params_agent=None, seed=0):
    """Per action a: (executed motions (n, 3), odometry errors (n, 3)) of a rollout with
    `agent`'s config (its compiled walk), the noise parameters of `params_agent` (default
    the same agent): forward and left translation in the step's start frame, heading
    change unwrapped around the commanded turn."""
    cfg = WalkConfig(steps=STEPS, walks_per_scene=WALKS, agent=agent)
    params = walk_params(dataclasses.replace(cfg, agent=params_agent or agent))
    rng = np.random.default_rng(seed)
    starts = np.c_[np.full((WALKS, 2), ROOM * 0.05 / 2), rng.uniform(-np.pi, np.pi, WALKS)]
    tr = walk.rollout(jax.random.key(seed), room, cfg, policy=uniform_actions, params=params,
                      start_poses=starts)
    pose = np.concatenate([np.asarray(tr.pose), np.asarray(tr.final_pose)[:, None]],
                          1).astype(np.float64)
    est = np.concatenate([np.asarray(tr.est_pose), np.asarray(tr.final_est_pose)[:, None]],
                         1).astype(np.float64)
    # far from the walls (the border ring of cells): nothing was clipped
    wall = np.minimum(pose[..., :2] - 0.05, ROOM * 0.05 - 0.05 - pose[..., :2]).min()
    assert wall > agent.radius + 1.5, wall
    a = np.asarray(tr.action).reshape(-1)
    pa = params_agent or agent
    cmd_yaw = R.commanded(pa.forward_m, pa.turn_deg, pa.around_deg)[a, 2]
    motion = R.relative(pose[:, :-1].reshape(-1, 3), pose[:, 1:].reshape(-1, 3), cmd_yaw)
    reading = R.relative(est[:, :-1].reshape(-1, 3), est[:, 1:].reshape(-1, 3), cmd_yaw)
    odo = reading - motion
    return {k: (motion[a == k], odo[a == k]) for k in range(4)}


def mixture_moments(w, mu, cov):
    """Mean (3,) and covariance (3, 3) of the Gaussian mixture sum_k w_k N(mu_k, cov_k)."""
    mean = sum(wk * mk for wk, mk in zip(w, mu, strict=True))
    second = sum(wk * (ck + np.outer(mk, mk)) for wk, mk, ck in zip(w, mu, cov, strict=True))
    return mean, second - np.outer(mean, mean)


def check_moments(x, mean, cov, what=""):
    """Sample mean and covariance of x (n, 3) against (mean, cov), each entry within 4
    standard errors of its sample statistic (SE of a covariance entry: the standard
    deviation of the centred products / sqrt(n))."""
    n = len(x)
    assert n > 5000, (what, n)
    m = x.mean(0)
    se_mean = x.std(0) / math.sqrt(n)
    assert np.all(np.abs(m - mean) <= 4 * se_mean + 1e-12), (what, m, mean, se_mean)
    c = x - m
    prod = c[:, :, None] * c[:, None, :]
    se_cov = prod.std(0) / math.sqrt(n)
    assert np.all(np.abs(prod.mean(0) - cov) <= 4 * se_cov + 1e-15), (what, prod.mean(0), cov,
                                                                      se_cov)


# ------------------------------------------------------------------ 'ans' actuation
@pytest.mark.parametrize("turn_deg", [10.0, 45.0])
def test_ans_actuation_moments_of_the_rollout_words(room, turn_deg):
    """crjax's walks (the default config's compiled rollout; 45-degree turns through its
    parameters) sample each action's JSON mixture: turn around the turn-left mixture with
    its mean moved to 180 degrees, 45-degree turns the turn mixtures with their means
    moved to +/- 45 degrees, 10-degree turns as fitted (mean 11.26 degrees)."""
    agent = AgentConfig(turn_deg=turn_deg)
    samples = rollout_samples(room, AgentConfig(), agent, seed=int(turn_deg))
    mixtures = R.ans_mixtures(turn_deg=turn_deg)
    for a in range(4):
        mean, cov = mixture_moments(*mixtures[a])
        check_moments(samples[a][0], mean, cov, f"action {a}")
        # the same moments from crjax's own tables, a second check of its conversion
        w, mu, c = noise.ans_actuation(agent)
        m2, c2 = noise.mixture_moments(w[a], mu[a], c[a])
        np.testing.assert_allclose(m2, mean, rtol=0, atol=1e-12)
        np.testing.assert_allclose(c2, cov, rtol=0, atol=1e-12)
    yaw = [mixture_moments(*mixtures[a])[0][2] for a in range(4)]
    assert yaw[3] == pytest.approx(math.pi, abs=1e-12)
    if turn_deg == 45.0:
        assert yaw[1] == pytest.approx(math.radians(45))
        assert yaw[2] == pytest.approx(-math.radians(45))
    else:
        assert math.degrees(yaw[1]) == pytest.approx(11.263, abs=1e-3)


def test_ans_moment_check_has_power(room):
    """The moment check rejects crjax's walks with the noise's spread scaled by 1.1 (the
    Cholesky factors of every component) or the forward mixture's mean moved by 1 mm."""
    agent = AgentConfig()
    cfg = WalkConfig(steps=STEPS, walks_per_scene=WALKS, agent=agent)
    base = walk_params(cfg)
    mixtures = R.ans_mixtures()
    mean, cov = mixture_moments(*mixtures[0])
    for p in (base.replace(noise=base.noise.replace(act_chol=base.noise.act_chol * 1.1)),
              base.replace(noise=base.noise.replace(
                  act_mu=base.noise.act_mu.at[0, :, 0].add(0.001)))):
        starts = np.c_[np.full((WALKS, 2), ROOM * 0.05 / 2), np.zeros(WALKS)]
        tr = walk.rollout(jax.random.key(3), room, cfg, policy=uniform_actions, params=p,
                          start_poses=starts)
        pose = np.concatenate([np.asarray(tr.pose), np.asarray(tr.final_pose)[:, None]],
                              1).astype(np.float64)
        fw = np.asarray(tr.action).reshape(-1) == 0
        x = R.relative(pose[:, :-1].reshape(-1, 3), pose[:, 1:].reshape(-1, 3))[fw]
        with pytest.raises(AssertionError):
            check_moments(x, mean, cov)


# ------------------------------------------------------------------ 'ans' odometry
def test_ans_odometry_moments_of_the_rollout_words(room):
    """With odometry 'ans', the reading of each step is the true relative motion plus a
    sample of the JSON's odometry mixture of its action (yaw error in degrees in the
    JSON) times the noise level 1: reading minus true motion, recovered from the
    estimated and true poses, has the mixture's moments. The JSON has no turn-around
    model; crjax uses the turn-left one (checked against it)."""
    agent = AgentConfig(odometry="ans")
    samples = rollout_samples(room, agent, seed=7)
    odo = R.ans_odometry()
    for a in range(4):
        mean, cov = mixture_moments(*odo[a])
        check_moments(samples[a][1], mean, cov, f"action {a}")
    # actuation is sampled as without odometry noise
    mean, cov = mixture_moments(*R.ans_mixtures()[0])
    check_moments(samples[0][0], mean, cov, "forward actuation")


# ------------------------------------------------------------------ pyrobot
def pyrobot_expected(model: dict, agent: AgentConfig, action: int):
    """Mean (3,) and covariance (3, 3) of the executed motion (forward m, left m, yaw
    change rad) of `action` under habitat-sim's model, by scipy from the JSON's rule:
    each noise dimension an independent normal (std = sqrt(variance)) truncated at mean
    +/- 3 std, the along-heading noise of a move also bounded below by -0.95 x step and
    the yaw noise of a turn by -0.95 x turn (rad), then multiplied by the noise
    multiplier; the robot moves by step + along noise ahead and the lateral noise to its
    RIGHT, and turns by the commanded angle plus the yaw noise in the turn's direction
    (counter-clockwise for moves)."""
    kind = "linear_motion" if action == R.FORWARD else "rotational_motion"
    m = model[kind]
    means = list(m["translation"]["mean"]) + list(m["rotation"]["mean"])
    var = list(m["translation"]["variance_diag"]) + list(m["rotation"]["variance_diag"])
    step = agent.forward_m if action == R.FORWARD else 0.0
    turn = [0.0, agent.turn_deg, agent.turn_deg, agent.around_deg][action]
    mean3, var3 = [], []
    for dim in range(3):
        mu, sd = means[dim], math.sqrt(var[dim])
        if sd == 0:
            mean3.append(mu)
            var3.append(0.0)
            continue
        lo, hi = mu - 3 * sd, mu + 3 * sd
        if action == R.FORWARD and dim == 0:
            lo = max(lo, -0.95 * step)
        if action != R.FORWARD and dim == 2:
            lo = max(lo, -0.95 * math.radians(turn))
        d = stats.truncnorm((lo - mu) / sd, (hi - mu) / sd, loc=mu, scale=sd)
        mean3.append(d.mean())
        var3.append(d.var())
    k = agent.noise_multiplier
    sign = -1.0 if action == R.RIGHT else 1.0  # the commanded turn's direction
    cmd = R.commanded(agent.forward_m, agent.turn_deg, agent.around_deg)[action]
    mean = np.array([step + k * mean3[0], -k * mean3[1], cmd[2] + sign * k * mean3[2]])
    return mean, np.diag(np.array(var3) * k ** 2)


def test_pyrobot_rule_is_the_jsons():
    """The truncation rule `pyrobot_expected` encodes is the one the JSON states."""
    text = " ".join(R.load_noise()["habitat_pyrobot"]["meaning"].split())
    for phrase in ("truncated at mean +/- 3 std", "bounded below by -0.95 x step",
                   "yaw noise of a turn below by -0.95 x turn (in rad)",
                   "Both are then multiplied by a noise multiplier",
                   "its sign flips for right turns", "lateral noise to its right"):
        assert phrase in text, phrase


@pytest.mark.parametrize("robot,ctrl,mult", [("LoCoBot", "ILQR", 1.0),
                                             ("LoCoBot", "Proportional", 0.5),
                                             ("LoCoBot-Lite", "Movebase", 1.0)])
def test_pyrobot_moments_of_the_rollout_words(room, robot, ctrl, mult):
    """habitat-sim's truncated normals (the pyrobot config's compiled rollout, each
    robot, controller and multiplier through its parameters)."""
    agent = AgentConfig(noise="pyrobot", pyrobot_robot=robot, pyrobot_controller=ctrl,
                        noise_multiplier=mult)
    samples = rollout_samples(room, AgentConfig(noise="pyrobot"), agent, seed=11)
    model = R.load_noise()["habitat_pyrobot"]["models"][robot][ctrl]
    for a in range(4):
        mean, cov = pyrobot_expected(model, agent, a)
        check_moments(samples[a][0], mean, cov, f"{robot} {ctrl} action {a}")


# ------------------------------------------------------------------ the other generator
@pytest.mark.parametrize("model", ["ans", "pyrobot"])
def test_dynamics_step_generator_moments(model):
    """`dynamics.step`'s generator (`noise.draw`, jax.random words) samples the same
    models: forward and turn-right motions against the JSON moments."""
    agent = AgentConfig(noise=model)
    p = noise.make_noise_params(agent)
    n = 100_000
    for a in (0, 2):
        rand = noise.draw(jax.random.key(a), model, "commanded", (n,))
        act = jax.vmap(lambda r: noise.sample_actuation(r, jnp.int32(a), p, model))  # noqa: B023 (called at once)
        x = np.asarray(act(rand), np.float64)
        if model == "ans":
            mean, cov = mixture_moments(*R.ans_mixtures()[a])
        else:
            locobot = R.load_noise()["habitat_pyrobot"]["models"]["LoCoBot"]
            mean, cov = pyrobot_expected(locobot["ILQR"], agent, a)
        check_moments(x, mean, cov, f"{model} action {a}")


def test_rows_picked_by_gathers_are_the_rows_picked_by_selects():
    """The walk's 'plain' form picks table rows with gathers (`gather=True`), the CPU form
    with chains of selects: the same motions, odometry errors and commanded motions for
    every noise model and action (their draws random, the actions mixed in one batch)."""
    n = 4096
    action = jnp.asarray(np.random.default_rng(0).integers(0, 4, n), jnp.int32)
    for model in ("ans", "pyrobot", "none"):
        agent = AgentConfig(noise=model, odometry="ans")
        p = noise.make_noise_params(agent)
        rand = noise.draw(jax.random.key(5), model, "ans", (n,))

        def both(fn):
            return [np.asarray(jax.jit(jax.vmap(lambda r, a: fn(r, a, g)))(rand, action))  # noqa: B023 (called at once)
                    for g in (False, True)]

        for what, fn in (
                ("actuation", lambda r, a, g: noise.sample_actuation(r, a, p, model, gather=g)),  # noqa: B023 (used in this iteration)
                ("odometry", lambda r, a, g: noise.sample_odometry_error(r, a, p, gather=g)),  # noqa: B023 (used in this iteration)
                ("commanded", lambda r, a, g: noise.commanded(a, p, gather=g))):  # noqa: B023 (used in this iteration)
            select, gather = both(fn)
            assert np.abs(select).max() > 0, (model, what)
            np.testing.assert_allclose(gather, select, rtol=1e-6, atol=1e-7,
                                       err_msg=f"{model} {what}")


def test_none_is_exact():
    p = noise.make_noise_params(AgentConfig(noise="none"))
    for a in range(4):
        x = np.asarray(noise.sample_actuation({}, jnp.int32(a), p, "none"))
        np.testing.assert_array_equal(x, R.commanded()[a].astype(np.float32))


def test_config_errors_name_the_field():
    with pytest.raises(ConfigError, match="agent.radius"):
        AgentConfig(radius=-0.1)
    with pytest.raises(ConfigError, match="agent.noise"):
        AgentConfig(noise="gaussian")
    with pytest.raises(ConfigError, match="pyrobot_robot"):
        AgentConfig(noise="pyrobot", pyrobot_robot="Roomba")
    with pytest.raises(ConfigError, match="pyrobot_controller"):
        AgentConfig(noise="pyrobot", pyrobot_controller="PID")
    with pytest.raises(ConfigError, match="noise_multiplier"):
        dataclasses.replace(AgentConfig(), noise_multiplier=-1.0)
