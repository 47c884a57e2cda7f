import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from crjax.sim import noise
from crjax.config import AgentConfig, ConfigError

N = 200_000


def _samples(agent, action, odometry=False):
    p = noise.make_noise_params(agent)
    rand = noise.draw(jax.random.key(action), agent.noise, "ans" if odometry else "commanded", (N,))
    if odometry:
        f = lambda r: noise.sample_odometry_error(r, jnp.int32(action), p)  # noqa: E731
    else:
        f = lambda r: noise.sample_actuation(r, jnp.int32(action), p, agent.noise)  # noqa: E731
    return np.asarray(jax.vmap(f, axis_size=N)(rand), np.float64)


def _check_moments(x, mean, cov):
    se = np.sqrt(np.diag(cov) / N)
    assert np.all(np.abs(x.mean(0) - mean) < 5 * se + 1e-9), (x.mean(0), mean)
    c = np.cov(x.T)
    sd = np.sqrt(np.diag(cov))
    # covariance entries agree to within a few percent of the scale
    assert np.all(np.abs(c - cov) <= 0.04 * np.outer(sd, sd) + 1e-12), (c, cov)


@pytest.mark.parametrize("turn_deg", [10.0, 45.0])
def test_ans_actuation_moments(turn_deg):
    agent = AgentConfig(noise="ans", turn_deg=turn_deg)
    w, mu, cov = noise.ans_actuation(agent)
    for a in range(4):
        mean, c = noise.mixture_moments(w[a], mu[a], cov[a])
        _check_moments(_samples(agent, a), mean, c)
    # the shifted means (paper: turn around ~ turn left with mean 180 deg)
    yaw = [noise.mixture_moments(w[a], mu[a], cov[a])[0][2] for a in range(4)]
    assert yaw[3] == pytest.approx(math.pi, abs=1e-9)
    if turn_deg == 45.0:
        assert yaw[1] == pytest.approx(math.radians(45)) and yaw[2] == pytest.approx(-math.radians(45))
    else:  # the fitted LoCoBot turns are kept as measured (mean ~11 degrees)
        assert math.degrees(yaw[1]) == pytest.approx(11.263, abs=1e-3)


def test_ans_mixture_moments_from_the_json_numbers():
    # hand check of the first forward component's weight and mean against the data file
    d = noise.noise_data()["active_neural_slam"]["actuation"]["forward"]
    w, mu, cov = noise.ans_actuation(AgentConfig())
    assert w[0, 0] == pytest.approx(d[0]["weight"] / (d[0]["weight"] + d[1]["weight"]))
    assert mu[0, 0, 0] == pytest.approx(d[0]["mean"][0])
    assert mu[0, 0, 2] == pytest.approx(math.radians(d[0]["mean"][2]))


def test_ans_odometry_moments():
    agent = AgentConfig(odometry="ans")
    odo = noise.noise_data()["active_neural_slam"]["odometry"]
    for a, name in enumerate(["forward", "turn_left", "turn_right"]):
        w, mu, cov = noise._mixture(odo[name])
        mean, c = noise.mixture_moments(w, mu, cov)
        _check_moments(_samples(agent, a, odometry=True), mean, c)


@pytest.mark.parametrize("robot,ctrl,mult", [("LoCoBot", "ILQR", 1.0), ("LoCoBot", "Proportional", 0.5),
                                             ("LoCoBot-Lite", "Movebase", 1.0)])
def test_pyrobot_moments_against_scipy_truncnorm(robot, ctrl, mult):
    agent = AgentConfig(noise="pyrobot", pyrobot_robot=robot, pyrobot_controller=ctrl,
                        noise_multiplier=mult)
    model = noise.pyrobot_models()[robot][ctrl]
    cmd = noise.commanded_motion(agent)
    for a in range(4):
        m = model["linear_motion" if a == 0 else "rotational_motion"]
        means = list(m["translation"]["mean"]) + list(m["rotation"]["mean"])
        var = list(m["translation"]["variance_diag"]) + list(m["rotation"]["variance_diag"])
        turn = [agent.forward_m, math.radians(agent.turn_deg), math.radians(agent.turn_deg),
                math.radians(agent.around_deg)][a]
        ref_mean, ref_var = [], []
        for dim in range(3):
            mu, sd = means[dim], math.sqrt(var[dim])
            if sd == 0:
                ref_mean.append(mu * mult); ref_var.append(0.0); continue
            lo, hi = mu - 3 * sd, mu + 3 * sd
            if (a == 0 and dim == 0) or (a > 0 and dim == 2):
                lo = max(lo, -0.95 * turn)
            dist = stats.truncnorm((lo - mu) / sd, (hi - mu) / sd, loc=mu, scale=sd)
            ref_mean.append(dist.mean() * mult); ref_var.append(dist.var() * mult ** 2)
        x = _samples(agent, a)
        sign_yaw = -1.0 if a == 2 else 1.0
        # our axes: forward, LEFT (habitat's lateral noise points right), yaw ccw
        expect = np.array([cmd[a, 0] + ref_mean[0], -ref_mean[1], cmd[a, 2] + sign_yaw * ref_mean[2]])
        _check_moments(x, expect, np.diag(ref_var))


def test_none_is_exact():
    x = _samples(AgentConfig(noise="none"), 0)
    assert np.all(x == np.array([0.25, 0, 0], np.float32))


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
