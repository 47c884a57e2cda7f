"""LoCoBot actuation and odometry noise models as traced arrays, and their samplers.

All motions are `(forward_m, left_m, yaw_rad)` in the robot's frame at the start of the
action (yaw counter-clockwise). Actions: 0 forward, 1 turn left, 2 turn right,
3 turn around (see `crjax.config`).

Models (numbers in `crjax/data/noise_models.json`):
- 'ans': the Active Neural SLAM Gaussian mixtures. A sample is the whole executed motion.
  Turn around uses the turn-left mixture with every component's yaw mean shifted so the
  mixture's mean yaw is `around_deg`; a commanded turn other than the fitted 10 degrees
  shifts the turn mixtures' yaw means likewise to +/- `turn_deg`; a forward step other than
  the fitted 0.25 m scales the forward mixture's translation (means and spread).
- 'pyrobot': habitat-sim's truncated Gaussians (robot, controller, multiplier).
- 'none': the commanded motion exactly.
"""
from __future__ import annotations

import dataclasses
import functools
import json
import math
from importlib import resources

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from .config import AgentConfig

K_MAX = 2  # mixture components per action
_DEG = math.pi / 180.0


@functools.lru_cache(maxsize=1)
def noise_data() -> dict:
    """The packaged noise-model numbers (a copy of shared/data/noise_models.json)."""
    text = resources.files("crjax").joinpath("data/noise_models.json").read_text()
    return json.loads(text)


def pyrobot_models() -> dict:
    """{robot: {controller: model}} of the habitat-sim PyRobot noise models."""
    return noise_data()["habitat_pyrobot"]["models"]


@struct.dataclass
class NoiseParams:
    """Traced noise-model arrays. Index 0..3 is the action.

    commanded: (4, 3) commanded motion per action.
    act_w, act_mu, act_chol: (4, K), (4, K, 3), (4, K, 3, 3) actuation mixture (for 'ans'
        and 'none'; for 'none' the mean is the commanded motion and the spread is zero).
    py_mean, py_std, py_lo, py_hi: (4, 3) pyrobot noise per action, axes
        (along m, lateral-right m, yaw rad in the turn's direction), truncation bounds
        in noise units, before the multiplier.
    multiplier: () pyrobot noise multiplier.
    odo_w, odo_mu, odo_chol: odometry error mixtures, odo_level: () scale.
    """

    commanded: jax.Array
    act_w: jax.Array
    act_mu: jax.Array
    act_chol: jax.Array
    py_mean: jax.Array
    py_std: jax.Array
    py_lo: jax.Array
    py_hi: jax.Array
    multiplier: jax.Array
    odo_w: jax.Array
    odo_mu: jax.Array
    odo_chol: jax.Array
    odo_level: jax.Array


def commanded_motion(agent: AgentConfig) -> np.ndarray:
    t, a = agent.turn_deg * _DEG, agent.around_deg * _DEG
    return np.array([[agent.forward_m, 0, 0], [0, 0, t], [0, 0, -t], [0, 0, a]], np.float64)


def _mixture(components: list[dict]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """JSON components (yaw in degrees) -> weights (K,), means (K,3), covs (K,3,3), yaw in rad."""
    unit = np.array([1.0, 1.0, _DEG])
    w = np.zeros(K_MAX)
    mu = np.zeros((K_MAX, 3))
    cov = np.zeros((K_MAX, 3, 3))
    for k, c in enumerate(components):
        w[k] = c["weight"]
        mu[k] = np.asarray(c["mean"]) * unit
        cov[k] = np.asarray(c["covariance"]) * np.outer(unit, unit)
    return w / w.sum(), mu, cov


def _shift_yaw_mean(w, mu, target):
    mu = mu.copy()
    mu[:, 2] += target - float(np.dot(w, mu[:, 2]))
    return mu


def ans_actuation(agent: AgentConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The 'ans' actuation mixtures for the agent's commanded motions (yaw in rad)."""
    act = noise_data()["active_neural_slam"]["actuation"]
    fitted = noise_data()["active_neural_slam"]["commanded"]
    ws, mus, covs = [], [], []
    fw, fmu, fcov = _mixture(act["forward"])
    s = agent.forward_m / fitted["forward_m"]
    scale = np.array([s, s, 1.0])
    ws.append(fw); mus.append(fmu * scale); covs.append(fcov * np.outer(scale, scale))
    native = fitted["turn_deg"]
    for name, target, fitted_yaw in (("turn_left", agent.turn_deg, native),
                                     ("turn_right", -agent.turn_deg, -native),
                                     ("turn_left", agent.around_deg, native)):
        w, mu, cov = _mixture(act[name])
        if abs(target - fitted_yaw) > 1e-9:  # not the fitted command: move the mean there
            mu = _shift_yaw_mean(w, mu, target * _DEG)
        ws.append(w); mus.append(mu); covs.append(cov)
    return np.stack(ws), np.stack(mus), np.stack(covs)


def _pyrobot_arrays(agent: AgentConfig):
    model = pyrobot_models()[agent.pyrobot_robot][agent.pyrobot_controller]
    mean = np.zeros((4, 3)); std = np.zeros((4, 3)); lo = np.zeros((4, 3)); hi = np.zeros((4, 3))
    turn = {1: agent.turn_deg * _DEG, 2: agent.turn_deg * _DEG, 3: agent.around_deg * _DEG}
    for a in range(4):
        m = model["linear_motion" if a == 0 else "rotational_motion"]
        mean[a, :2] = m["translation"]["mean"]
        mean[a, 2] = m["rotation"]["mean"][0]
        var = np.array(list(m["translation"]["variance_diag"]) + list(m["rotation"]["variance_diag"]))
        std[a] = np.sqrt(var)
        lo[a] = mean[a] - 3 * std[a]
        hi[a] = mean[a] + 3 * std[a]
        if a == 0:
            lo[a, 0] = max(lo[a, 0], -0.95 * agent.forward_m)
        else:
            lo[a, 2] = max(lo[a, 2], -0.95 * turn[a])
    return mean, std, lo, hi


def make_noise_params(agent: AgentConfig) -> NoiseParams:
    """Traced arrays for the agent's noise model (the unused model's arrays are kept, so
    the pytree structure does not depend on the choice)."""
    cmd = commanded_motion(agent)
    if agent.noise == "ans":
        w, mu, cov = ans_actuation(agent)
    else:
        w = np.tile(np.eye(1, K_MAX), (4, 1))
        mu = np.repeat(cmd[:, None, :], K_MAX, axis=1)
        cov = np.zeros((4, K_MAX, 3, 3))
    chol = np.zeros_like(cov)
    for a in range(4):
        for k in range(K_MAX):
            if w[a, k] > 0 and np.any(cov[a, k]):
                chol[a, k] = np.linalg.cholesky(cov[a, k])
    robot = agent.pyrobot_robot if agent.noise == "pyrobot" else "LoCoBot"
    ctrl = agent.pyrobot_controller if agent.noise == "pyrobot" else "ILQR"
    pm, ps, plo, phi = _pyrobot_arrays(dataclasses.replace(agent, pyrobot_robot=robot,
                                                           pyrobot_controller=ctrl))
    odo = noise_data()["active_neural_slam"]["odometry"]
    ow, omu, ocov = zip(*[_mixture(odo[n]) for n in ("forward", "turn_left", "turn_right", "turn_left")])
    ochol = np.stack([[np.linalg.cholesky(c) if np.any(c) else np.zeros((3, 3)) for c in cs] for cs in ocov])
    f = lambda x: jnp.asarray(np.asarray(x), jnp.float32)  # noqa: E731
    return NoiseParams(commanded=f(cmd), act_w=f(w), act_mu=f(mu), act_chol=f(chol),
                       py_mean=f(pm), py_std=f(ps), py_lo=f(plo), py_hi=f(phi),
                       multiplier=f(agent.noise_multiplier), odo_w=f(np.stack(ow)),
                       odo_mu=f(np.stack(omu)), odo_chol=f(ochol), odo_level=f(agent.odometry_noise))


def mixture_moments(w: np.ndarray, mu: np.ndarray, cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (3,) and covariance (3,3) of a Gaussian mixture."""
    mean = np.einsum("k,ki->i", w, mu)
    second = np.einsum("k,kij->ij", w, cov + np.einsum("ki,kj->kij", mu, mu))
    return mean, second - np.outer(mean, mean)


# Randomness is drawn in bulk (one call per walk for all its steps, which is several times
# faster than splitting keys every step) and handed to the samplers as uniforms/normals.
def draw(key: jax.Array, model: str, odometry: str, shape: tuple[int, ...] = ()) -> dict:
    """All random numbers the noise samplers need for `shape` steps.

    Returns {'act_u': (...,), 'act_z': (..., 3), 'odo_u', 'odo_z'} as needed by the models
    (entries a model does not use are omitted).
    """
    k_au, k_az, k_ou, k_oz = jax.random.split(key, 4)
    out = {}
    if model == "ans":
        out["act_u"] = jax.random.uniform(k_au, shape)
        out["act_z"] = jax.random.normal(k_az, shape + (3,))
    elif model == "pyrobot":
        out["act_z"] = jax.random.uniform(k_az, shape + (3,), minval=1e-7, maxval=1 - 1e-7)
    if odometry == "ans":
        out["odo_u"] = jax.random.uniform(k_ou, shape)
        out["odo_z"] = jax.random.normal(k_oz, shape + (3,))
    return out


def _mixture_sample(u, z, w, mu, chol):
    k = jnp.minimum(jnp.sum(u >= jnp.cumsum(w)[:-1]), w.shape[0] - 1)
    return mu[k] + chol[k] @ z


def _pyrobot_sample(u, action, p: NoiseParams):
    """Inverse-CDF sample of habitat-sim's truncated normals from uniforms u (3,)."""
    from jax.scipy.special import ndtr, ndtri

    mean, std = p.py_mean[action], p.py_std[action]
    safe = jnp.where(std > 0, std, 1.0)
    a = ndtr((p.py_lo[action] - mean) / safe)
    b = ndtr((p.py_hi[action] - mean) / safe)
    z = ndtri(a + u * (b - a))
    n = jnp.where(std > 0, mean + std * z, mean) * p.multiplier
    cmd = p.commanded[action]
    sign = jnp.where(action == 2, -1.0, 1.0)  # yaw noise follows the turn; ccw for moves
    # habitat-sim's lateral axis points right; ours points left
    return jnp.stack([cmd[0] + n[0], -n[1], cmd[2] + sign * n[2]])


def sample_actuation(rand: dict, action: jax.Array, p: NoiseParams, model: str) -> jax.Array:
    """Executed motion (3,) = (forward m, left m, yaw rad) of `action` under `model`,
    from one step's entries of `draw(...)`."""
    if model == "pyrobot":
        return _pyrobot_sample(rand["act_z"], action, p)
    if model == "none":
        return p.commanded[action]
    return _mixture_sample(rand["act_u"], rand["act_z"], p.act_w[action], p.act_mu[action],
                           p.act_chol[action])


def sample_odometry_error(rand: dict, action: jax.Array, p: NoiseParams) -> jax.Array:
    """Odometry reading error (3,) of `action` (ANS odometry mixtures x odo_level)."""
    return p.odo_level * _mixture_sample(rand["odo_u"], rand["odo_z"], p.odo_w[action],
                                         p.odo_mu[action], p.odo_chol[action])
