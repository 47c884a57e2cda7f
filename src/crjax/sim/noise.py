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
import math

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from crjax.config import AgentConfig, noise_data, pyrobot_models

K_MAX = 2  # mixture components per action
_DEG = math.pi / 180.0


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
    ws.append(fw)
    mus.append(fmu * scale)
    covs.append(fcov * np.outer(scale, scale))
    native = fitted["turn_deg"]
    for name, target, fitted_yaw in (("turn_left", agent.turn_deg, native),
                                     ("turn_right", -agent.turn_deg, -native),
                                     ("turn_left", agent.around_deg, native)):
        w, mu, cov = _mixture(act[name])
        if abs(target - fitted_yaw) > 1e-9:  # not the fitted command: move the mean there
            mu = _shift_yaw_mean(w, mu, target * _DEG)
        ws.append(w)
        mus.append(mu)
        covs.append(cov)
    return np.stack(ws), np.stack(mus), np.stack(covs)


def pyrobot_arrays(agent: AgentConfig):
    model = pyrobot_models()[agent.pyrobot_robot][agent.pyrobot_controller]
    mean = np.zeros((4, 3))
    std = np.zeros((4, 3))
    lo = np.zeros((4, 3))
    hi = np.zeros((4, 3))
    turn = {1: agent.turn_deg * _DEG, 2: agent.turn_deg * _DEG, 3: agent.around_deg * _DEG}
    for a in range(4):
        m = model["linear_motion" if a == 0 else "rotational_motion"]
        mean[a, :2] = m["translation"]["mean"]
        mean[a, 2] = m["rotation"]["mean"][0]
        var = np.array(list(m["translation"]["variance_diag"])
                       + list(m["rotation"]["variance_diag"]))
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
    pm, ps, plo, phi = pyrobot_arrays(dataclasses.replace(agent, pyrobot_robot=robot,
                                                           pyrobot_controller=ctrl))
    odo = noise_data()["active_neural_slam"]["odometry"]
    ow, omu, ocov = zip(*[_mixture(odo[n]) for n in
                          ("forward", "turn_left", "turn_right", "turn_left")], strict=True)
    ochol = np.stack([[np.linalg.cholesky(c) if np.any(c) else np.zeros((3, 3)) for c in cs]
                      for cs in ocov])
    f = lambda x: jnp.asarray(np.asarray(x), jnp.float32)  # noqa: E731
    return NoiseParams(commanded=f(cmd), act_w=f(w), act_mu=f(mu), act_chol=f(chol),
                       py_mean=f(pm), py_std=f(ps), py_lo=f(plo), py_hi=f(phi),
                       multiplier=f(agent.noise_multiplier), odo_w=f(np.stack(ow)),
                       odo_mu=f(np.stack(omu)), odo_chol=f(ochol),
                       odo_level=f(agent.odometry_noise))


def mixture_moments(w: np.ndarray, mu: np.ndarray,
                    cov: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean (3,) and covariance (3,3) of a Gaussian mixture."""
    mean = np.einsum("k,ki->i", w, mu)
    second = np.einsum("k,kij->ij", w, cov + np.einsum("ki,kj->kij", mu, mu))
    return mean, second - np.outer(mean, mean)


# ------------------------------------------------------------------ random words
# Rollouts draw their randomness inside the time loop, per walk and step, from a
# counter-based generator: word j of step t of a walk is word j % 2 of
# Threefry-2x32(seed, (t, j // 2)), where `seed` (2 uint32) is drawn once per walk from its
# key. Nothing is stored per step, and a walk's numbers depend on its seed and the step
# index only (not on the batch, nor on the number of steps).
_TF_ROTATIONS = ((13, 15, 26, 6), (17, 29, 16, 24))


def _rotl(x: jax.Array, d: int) -> jax.Array:
    return (x << jnp.uint32(d)) | (x >> jnp.uint32(32 - d))


def threefry2x32(k0: jax.Array, k1: jax.Array, x0: jax.Array,
                 x1: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Threefry-2x32 with 20 rounds (Salmon et al. 2011), elementwise on uint32 arrays.

    Bit-identical to `jax.extend.random.threefry_2x32` (tested), but written with plain
    integer ops so that XLA fuses it into the surrounding loop (about 10x faster on CPU).
    """
    k0, k1, x0, x1 = (jnp.asarray(v, jnp.uint32) for v in (k0, k1, x0, x1))
    ks = (k0, k1, k0 ^ k1 ^ jnp.uint32(0x1BD11BDA))
    x0 = x0 + ks[0]
    x1 = x1 + ks[1]
    for i in range(5):
        for r in _TF_ROTATIONS[i % 2]:
            x0 = x0 + x1
            x1 = _rotl(x1, r) ^ x0
        x0 = x0 + ks[(i + 1) % 3]
        x1 = x1 + ks[(i + 2) % 3] + jnp.uint32(i + 1)
    return x0, x1


def walk_seed(key: jax.Array) -> jax.Array:
    """(2,) uint32 stream seed of a walk, from its typed key (any PRNG implementation)."""
    return jax.random.bits(key, (2,), jnp.uint32)


def step_word_list(seed: jax.Array, t: jax.Array, n: int) -> list[jax.Array]:
    """The n uint32 random words of step `t` of the walk with stream seed `seed` (2,), as a
    list (no stacking: each word is an elementwise function of the seed and t)."""
    t = jnp.asarray(t).astype(jnp.uint32)
    out = []
    for c in range((n + 1) // 2):
        out.extend(threefry2x32(seed[0], seed[1], t, jnp.uint32(c)))
    return out[:n]


def step_words(seed: jax.Array, t: jax.Array, n: int) -> jax.Array:
    """(n,) uint32 random words of step `t` of the walk with stream seed `seed` (2,)."""
    return jnp.stack(step_word_list(seed, t, n)) if n else jnp.zeros((0,), jnp.uint32)


def words_per_step(model: str, odometry: str) -> int:
    """Random 32-bit words one step of the noise samplers consumes."""
    return (3 if model in ("ans", "pyrobot") else 0) + (3 if odometry == "ans" else 0)


def uniform_from_bits(bits: jax.Array, minval=0.0, maxval=1.0) -> jax.Array:
    """float32 uniforms in [minval, maxval) from the top 23 bits of uint32 words: the same
    transform as `jax.random.uniform`."""
    f = jax.lax.bitcast_convert_type((bits >> jnp.uint32(9)) | jnp.uint32(0x3F800000),
                                     jnp.float32) - 1.0
    if minval == 0.0 and maxval == 1.0:
        return f
    lo, hi = jnp.float32(minval), jnp.float32(maxval)
    return jnp.maximum(lo, f * (hi - lo) + lo)


_NORMAL_LO = float(np.nextafter(np.float32(-1.0), np.float32(0.0)))


def normal_from_bits(bits: jax.Array) -> jax.Array:
    """Standard normals from uint32 words (top 23 bits): the transform of
    `jax.random.normal`, sqrt(2) erfinv(u) with u uniform in (-1, 1)."""
    u = uniform_from_bits(bits, _NORMAL_LO, 1.0)
    return jnp.float32(np.sqrt(2.0)) * jax.lax.erf_inv(u)


def _spare_uniform(w: list[jax.Array]) -> jax.Array:
    """A uniform from the 9 low bits of each of three words (whose top 23 bits make three
    normals): 27 independent bits, of which the top 23 are used, as `uniform_from_bits`."""
    m = jnp.uint32(0x1FF)
    bits = (((w[0] & m) << jnp.uint32(23)) | ((w[1] & m) << jnp.uint32(14))
            | ((w[2] & m) << jnp.uint32(5)))
    return uniform_from_bits(bits)


def rand_from_words(words, model: str, odometry: str, stacked: bool = True) -> dict:
    """The random numbers of `draw` from (..., words_per_step) uint32 words (or a list of
    words_per_step arrays, one per word).

    'ans' (actuation or odometry): three words give the normal z (3,) from their top 23
    bits and the mixture uniform u from their 27 spare low bits, so a mixture sample costs
    three words. 'pyrobot': three uniforms in (1e-7, 1 - 1e-7).
    With `stacked=False` the 3-vectors are left as lists of arrays (see `stack_rand`).
    """
    if not isinstance(words, (list, tuple)):
        words = [words[..., j] for j in range(words.shape[-1])]
    out = {}
    i = 0
    if model == "ans":
        w = words[0:3]
        out["act_u"] = _spare_uniform(w)
        out["act_z"] = [normal_from_bits(x) for x in w]
        i = 3
    elif model == "pyrobot":
        out["act_z"] = [uniform_from_bits(x, 1e-7, 1 - 1e-7) for x in words[0:3]]
        i = 3
    if odometry == "ans":
        w = words[i:i + 3]
        out["odo_u"] = _spare_uniform(w)
        out["odo_z"] = [normal_from_bits(x) for x in w]
    return stack_rand(out) if stacked else out


def stack_rand(rand: dict) -> dict:
    """`rand_from_words(..., stacked=False)` -> the arrays `draw` returns."""
    return {k: jnp.stack(v, axis=-1) if isinstance(v, list) else v for k, v in rand.items()}


def draw(key: jax.Array, model: str, odometry: str, shape: tuple[int, ...] = ()) -> dict:
    """All random numbers the noise samplers need for `shape` steps.

    Returns {'act_u': (...,), 'act_z': (..., 3), 'odo_u', 'odo_z'} as needed by the models
    (entries a model does not use are omitted). Same distributions as the in-loop draws of
    `crjax.sim.walk` (`rand_from_words`), from `jax.random.bits(key)`.
    """
    n = words_per_step(model, odometry)
    if n == 0:
        return {}
    return rand_from_words(jax.random.bits(key, tuple(shape) + (n,), jnp.uint32), model, odometry)


# ------------------------------------------------------------------------ samplers
# The per-action tables are tiny (4 actions x K components), so a row is picked by a
# chain of selects on the row index: exact, and vectorised under vmap (XLA's CPU
# backend runs a gather one lane at a time); `gather=True` (the walk's 'plain' form,
# `dynamics.WALK_FORMS`) picks it with a gather, the same numbers. The 3x3 product is
# unrolled.
def _rows(table: jax.Array, idx: jax.Array, gather: bool = False) -> list[jax.Array]:
    """Row `idx` (clipped to the rows) of `table` (R, ...) for every element of idx:
    a list of its entries (flattened), each shaped like idx."""
    t = jnp.asarray(table).reshape(table.shape[0], -1)
    idx = jnp.clip(jnp.asarray(idx, jnp.int32), 0, t.shape[0] - 1)
    if gather:
        picked = t[idx]
        return [picked[..., i] for i in range(t.shape[1])]
    out = [jnp.broadcast_to(t[0, i], idx.shape) for i in range(t.shape[1])]
    for r in range(1, t.shape[0]):
        hit = idx == r
        out = [jnp.where(hit, t[r, i], o) for i, o in enumerate(out)]
    return out


def _action(action: jax.Array) -> jax.Array:
    return jnp.clip(jnp.asarray(action, jnp.int32), 0, 3)


def _mixture_sample(u, z, action, w, mu, chol, gather: bool = False):
    """mu[a, k] + chol[a, k] @ z with component k chosen by u against the cumulative
    weights of action a's mixture. w (4, K), mu (4, K, 3), chol (4, K, 3, 3)."""
    kmax = w.shape[-1]
    cw = _rows(jnp.cumsum(w, axis=-1), action, gather)
    k = jnp.int32(0)
    for j in range(kmax - 1):
        k = k + (u >= cw[j]).astype(jnp.int32)
    c = action * kmax + jnp.minimum(k, kmax - 1)
    m = _rows(mu.reshape(-1, 3), c, gather)
    ch = _rows(chol.reshape(-1, 9), c, gather)
    out = []
    for i in range(3):
        v = m[i]
        for j in range(3):
            v = v + ch[3 * i + j] * z[..., j]
        out.append(v)
    return jnp.stack(out, axis=-1)


def _pyrobot_sample(u, action, p: NoiseParams, gather: bool = False):
    """Inverse-CDF sample of habitat-sim's truncated normals from uniforms u (3,)."""
    from jax.scipy.special import ndtr, ndtri

    safe_tab = jnp.where(p.py_std > 0, p.py_std, 1.0)
    a_tab = ndtr((p.py_lo - p.py_mean) / safe_tab)  # per-action tables, not per sample
    b_tab = ndtr((p.py_hi - p.py_mean) / safe_tab)
    mean, std, a, b = (jnp.stack(_rows(t, action, gather))
                       for t in (p.py_mean, p.py_std, a_tab, b_tab))
    z = ndtri(a + u * (b - a))
    n = jnp.where(std > 0, mean + std * z, mean) * p.multiplier
    cmd0, _, cmd2 = _rows(p.commanded, action, gather)
    sign = jnp.where(action == 2, -1.0, 1.0)  # yaw noise follows the turn; ccw for moves
    # habitat-sim's lateral axis points right; ours points left
    return jnp.stack([cmd0 + n[0], -n[1], cmd2 + sign * n[2]])


def commanded(action: jax.Array, p: NoiseParams, *, gather: bool = False) -> jax.Array:
    """The commanded motion (3,) of `action`. gather: pick table rows with a gather
    instead of selects (the same numbers; see `_rows`)."""
    a = _action(action)
    return jnp.stack(_rows(p.commanded, a, gather))


def sample_actuation(rand: dict, action: jax.Array, p: NoiseParams, model: str, *,
                     gather: bool = False) -> jax.Array:
    """Executed motion (3,) = (forward m, left m, yaw rad) of `action` under `model`,
    from one step's entries of `draw(...)`. gather: as for `commanded`."""
    a = _action(action)
    if model == "pyrobot":
        return _pyrobot_sample(rand["act_z"], a, p, gather)
    if model == "none":
        return commanded(a, p, gather=gather)
    return _mixture_sample(rand["act_u"], rand["act_z"], a, p.act_w, p.act_mu, p.act_chol,
                           gather)


def sample_odometry_error(rand: dict, action: jax.Array, p: NoiseParams, *,
                          gather: bool = False) -> jax.Array:
    """Odometry reading error (3,) of `action` (ANS odometry mixtures x odo_level).
    gather: as for `commanded`."""
    return p.odo_level * _mixture_sample(rand["odo_u"], rand["odo_z"], _action(action), p.odo_w,
                                         p.odo_mu, p.odo_chol, gather)
