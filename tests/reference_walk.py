"""An independent NumPy reference of crjax's random walks, written from the paper's rules
(the paper's Sec. 4.1), docs/simulator.md
and the noise-model JSON alone. It imports nothing from crjax: it is given plain arrays
(a scene's occupied heights, its cell size, origin and floor clearance) and plain
numbers (radius, step, turns, policy probabilities), and reads the noise models from the
JSON file itself.

The rules, as stated there:

- The agent is a cylinder of radius r on a floor of square cells; a cell is an obstacle
  when its occupied height exceeds the floor clearance; outside the grid is blocked.
- Actions 0 forward (0.25 m), 1 turn left (+10 degrees, counter-clockwise), 2 turn right
  (-10 degrees), 3 turn around (180 degrees).
- Policy: forward / left / right with probabilities (0.6, 0.2, 0.2); right after a step
  whose bump sensor fired, turn around.
- A motion (forward m, left m, yaw rad) in the agent's frame at the start of the action
  translates the body along the straight segment to its end and turns it by the yaw.
  The cylinder never enters an obstacle: a translation that would is stopped before its
  first contact ("within 1 cm"; here `backoff` metres before it along the segment), the
  rotation is executed. The bump sensor fires for a stopped forward move only; a turn's
  small noisy translation is stopped the same way without a bump.
- Noise 'ans' (the Active Neural SLAM LoCoBot mixtures of the JSON): a sample is the
  whole executed motion: draw a component by weight, then a correlated 3-D normal with
  its covariance (JSON yaw in degrees). Turn around is the turn-left mixture with every
  component's yaw mean moved by the same amount so that the mixture's mean yaw is 180
  degrees; a commanded turn other than the JSON's fitted one moves the turn mixtures'
  means to +/- the commanded turn the same way; a forward step other than the fitted one
  scales the forward mixture's translation. Noise 'none': the commanded motion.
- Dead reckoning: the estimate composes the commanded motion, a bumped forward move
  counted as no translation.

Collisions are exact: the distance from the agent's centre to an obstacle cell is the
point-to-square distance, the first contact of a segment is where it enters the square
grown by r (two rectangles and four corner discs), computed in closed form in float64.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

FORWARD, LEFT, RIGHT, AROUND = 0, 1, 2, 3
NOISE_FILE = Path(__file__).resolve().parents[1] / "src" / "crjax" / "data" / "noise_models.json"


def wrap(a):
    """Angles into [-pi, pi)."""
    return (np.asarray(a, np.float64) + np.pi) % (2 * np.pi) - np.pi


def compose(pose, motion):
    """Apply motions (N, 3) (forward, left, yaw) in the frames of poses (N, 3)."""
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    return np.stack([pose[:, 0] + c * motion[:, 0] - s * motion[:, 1],
                     pose[:, 1] + s * motion[:, 0] + c * motion[:, 1],
                     wrap(pose[:, 2] + motion[:, 2])], 1)


def relative(pose0, pose1, commanded_yaw=None):
    """The motions (N, 3) taking poses0 to poses1, in poses0's frames. The yaw change is
    wrapped around `commanded_yaw` (N,) when given (so a turn around near +/- pi stays
    in one piece)."""
    d = pose1[:, :2] - pose0[:, :2]
    c, s = np.cos(pose0[:, 2]), np.sin(pose0[:, 2])
    dyaw = pose1[:, 2] - pose0[:, 2]
    ref = 0.0 if commanded_yaw is None else np.asarray(commanded_yaw, np.float64)
    return np.stack([c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1],
                     wrap(dyaw - ref) + ref], 1)


# ------------------------------------------------------------------ the noise models
def load_noise(path=None) -> dict:
    return json.loads(Path(path or NOISE_FILE).read_text())


def _components(items):
    """JSON components -> (weights (K,) summing to 1, means (K, 3), covariances (K, 3, 3)),
    yaw converted from degrees to radians."""
    to_rad = np.array([1.0, 1.0, math.pi / 180.0])
    w = np.array([c["weight"] for c in items], np.float64)
    mu = np.array([c["mean"] for c in items], np.float64) * to_rad
    cov = np.array([c["covariance"] for c in items], np.float64) * np.outer(to_rad, to_rad)
    return w / w.sum(), mu, cov


def _move_mean_yaw(w, mu, target):
    """Every component's yaw mean moved by one amount: the mixture's mean yaw becomes target."""
    mu = mu.copy()
    mu[:, 2] += target - np.sum(w * mu[:, 2])
    return mu


def ans_mixtures(forward_m=0.25, turn_deg=10.0, around_deg=180.0, data=None) -> list:
    """The 'ans' actuation mixture of each action [(w, mu, cov)] x 4, from the JSON."""
    data = load_noise() if data is None else data
    ans = data["active_neural_slam"]
    act, fitted = ans["actuation"], ans["commanded"]
    out = []
    w, mu, cov = _components(act["forward"])
    s = np.array([forward_m / fitted["forward_m"]] * 2 + [1.0])
    out.append((w, mu * s, cov * np.outer(s, s)))
    for name, target in (("turn_left", turn_deg), ("turn_right", -turn_deg),
                         ("turn_left", around_deg)):
        w, mu, cov = _components(act[name])
        if abs(abs(target) - fitted["turn_deg"]) > 1e-12:
            mu = _move_mean_yaw(w, mu, math.radians(target))
        out.append((w, mu, cov))
    return out


def ans_odometry(data=None) -> list:
    """The 'ans' odometry error mixture of each action (turn around: the turn-left one)."""
    data = load_noise() if data is None else data
    odo = data["active_neural_slam"]["odometry"]
    return [_components(odo[n]) for n in ("forward", "turn_left", "turn_right", "turn_left")]


def commanded(forward_m=0.25, turn_deg=10.0, around_deg=180.0) -> np.ndarray:
    t = math.radians(turn_deg)
    return np.array([[forward_m, 0, 0], [0, 0, t], [0, 0, -t], [0, 0, math.radians(around_deg)]])


def sample_motion(rng, action, mixtures):
    """One executed motion (N, 3) per action (N,) from the mixtures, by NumPy's Generator:
    a component by weight, then a correlated normal (its covariance's Cholesky factor)."""
    out = np.zeros((len(action), 3))
    for a, (w, mu, cov) in enumerate(mixtures):
        idx = np.flatnonzero(action == a)
        if not len(idx):
            continue
        k = rng.choice(len(w), size=len(idx), p=w)
        z = rng.standard_normal((len(idx), 3))
        chol = np.linalg.cholesky(cov)
        out[idx] = mu[k] + np.einsum("nij,nj->ni", chol[k], z)
    return out


# ------------------------------------------------------------------ exact geometry
class Floor:
    """Obstacle cells of a heightfield: height (H, W), row iy covering y in
    [origin_y + iy cell, origin_y + (iy + 1) cell), column ix likewise in x."""

    PAD = 2

    def __init__(self, height, cell, origin=(0.0, 0.0), floor_clearance=0.05):
        occ = np.asarray(height, np.float64) > float(floor_clearance)
        self.cell = float(cell)
        self.origin = np.asarray(origin, np.float64).reshape(2)
        self.shape = occ.shape
        # outside the grid is blocked: one ring of blocked cells around it. Only cells
        # with a free 4-neighbour can be nearest to a free point (the nearest point of the
        # obstacle set lies on its boundary), so only those are kept.
        pad = np.pad(occ, 1, constant_values=True)
        free = ~pad
        near_free = np.zeros_like(pad)
        near_free[1:, :] |= free[:-1, :]
        near_free[:-1, :] |= free[1:, :]
        near_free[:, 1:] |= free[:, :-1]
        near_free[:, :-1] |= free[:, 1:]
        # (H + 2 + 2 P, W + 2 + 2 P), cell (iy, ix) at [iy + 1 + P, ix + 1 + P]: beyond the
        # blocked ring nothing is an edge cell, so window indices may be clipped to the array
        self.edge = np.pad(pad & near_free, self.PAD, constant_values=False)

    def _candidates(self, lo, hi):
        """Edge cells meeting the boxes [lo, hi] (N, 2): (walk index (M,), x0 (M,), y0 (M,))
        of each such cell's lower corner, grouped by walk."""
        c = self.cell
        i0 = np.floor((lo - self.origin) / c).astype(np.int64)
        k = np.floor((hi - self.origin) / c).astype(np.int64) - i0 + 1  # (N, 2) box sizes
        out = []
        # walks with small boxes (turns) apart from the others: each group's window is
        # its largest box
        small = (k <= 10).all(1)
        for sel in (np.flatnonzero(small), np.flatnonzero(~small)):
            if len(sel):
                out.append(self._window(sel, i0[sel], k[sel].max(0)))
        n, x0, y0 = ((np.concatenate(v) for v in zip(*out, strict=True)) if out
                     else (np.zeros(0, np.int64),) * 3)
        return n, x0, y0

    def _window(self, walks, i0, k):
        h, w = self.edge.shape
        off = 1 + self.PAD
        ix = np.clip(i0[:, 0:1] + np.arange(k[0]) + off, 0, w - 1)  # columns of self.edge (n, kx)
        iy = np.clip(i0[:, 1:2] + np.arange(k[1]) + off, 0, h - 1)
        flat = (iy * w)[:, :, None] + ix[:, None, :]
        f = np.flatnonzero(self.edge.ravel()[flat.reshape(-1)])
        per = k[0] * k[1]
        n, j = np.divmod(f, per)
        jy, jx = np.divmod(j, k[0])
        x0 = self.origin[0] + (i0[n, 0] + jx) * self.cell
        y0 = self.origin[1] + (i0[n, 1] + jy) * self.cell
        return walks[n], x0, y0

    def clearance(self, xy, reach=1.0):
        """Exact distance (N,) from points (N, 2) outside obstacles to the obstacle set
        (capped at `reach`)."""
        xy = np.asarray(xy, np.float64).reshape(-1, 2)
        n, x0, y0 = self._candidates(xy - reach, xy + reach)
        d = _point_square(xy[n, 0], xy[n, 1], x0, y0, self.cell)
        out = np.full(len(xy), float(reach))
        np.minimum.at(out, n, d)
        return np.minimum(out, reach)

    def sweep(self, p0, delta, radius, band=0.02, with_margin=True):
        """Segments p0 (N, 2) -> p0 + delta. Returns (contact (N,), margin (N,)):
        contact: the first fraction s in [0, 1) of the segment where the cylinder of
        `radius` touches an obstacle (inf if it never does); margin: the least clearance
        along the segment minus the radius (exact up to `band`, reported as `band` above it;
        None without `with_margin`)."""
        p0 = np.asarray(p0, np.float64)
        delta = np.asarray(delta, np.float64)
        p1 = p0 + delta
        pad = radius + band
        n, x0, y0 = self._candidates(np.minimum(p0, p1) - pad, np.maximum(p0, p1) + pad)
        c = self.cell
        px, py, dx, dy = p0[n, 0], p0[n, 1], delta[n, 0], delta[n, 1]
        t = _enter_grown_square(px, py, dx, dy, x0, y0, c, radius)
        contact = np.full(len(p0), np.inf)
        np.minimum.at(contact, n, t)
        if not with_margin:
            return contact, None
        dist = _segment_square(px, py, dx, dy, x0, y0, c)
        margin = np.full(len(p0), band + radius)
        np.minimum.at(margin, n, dist)
        return contact, np.minimum(margin - radius, band)


def _point_square(px, py, x0, y0, c):
    ddx = np.maximum(np.maximum(x0 - px, px - (x0 + c)), 0.0)
    ddy = np.maximum(np.maximum(y0 - py, py - (y0 + c)), 0.0)
    return np.hypot(ddx, ddy)


def _slab(p, d, lo, hi, strict):
    """The parameter interval (t0, t1) of p + t d inside [lo, hi] (strict: the open
    interval), (inf, -inf) if empty."""
    with np.errstate(divide="ignore", invalid="ignore"):
        ta, tb = (lo - p) / d, (hi - p) / d
    t0, t1 = np.minimum(ta, tb), np.maximum(ta, tb)
    inside = (p > lo) & (p < hi) if strict else (p >= lo) & (p <= hi)
    still = d == 0
    t0 = np.where(still, np.where(inside, -np.inf, np.inf), t0)
    t1 = np.where(still, np.where(inside, np.inf, -np.inf), t1)
    return t0, t1


def _rect_interval(px, py, dx, dy, xlo, xhi, ylo, yhi, strict):
    ax, bx = _slab(px, dx, xlo, xhi, strict)
    ay, by = _slab(py, dy, ylo, yhi, strict)
    return np.maximum(ax, ay), np.minimum(bx, by)


def _enter_grown_square(px, py, dx, dy, x0, y0, c, r):
    """First t in [0, 1) at which p + t d enters the open set of points closer than r to
    the square [x0, x0 + c] x [y0, y0 + c] (inf if none)."""
    best = np.full(px.shape, np.inf)

    def take(t0, t1):
        hit = (t1 > t0) & (t1 > 0) & (t0 < 1)
        np.minimum(best, np.where(hit, np.maximum(t0, 0.0), np.inf), out=best)

    take(*_rect_interval(px, py, dx, dy, x0 - r, x0 + c + r, y0, y0 + c, True))
    take(*_rect_interval(px, py, dx, dy, x0, x0 + c, y0 - r, y0 + c + r, True))
    a = dx * dx + dy * dy
    moving = a > 0
    safe_a = np.where(moving, a, 1.0)
    for cx, cy in ((x0, y0), (x0 + c, y0), (x0, y0 + c), (x0 + c, y0 + c)):
        ex, ey = px - cx, py - cy
        b = dx * ex + dy * ey
        q = ex * ex + ey * ey - r * r
        disc = b * b - a * q
        root = np.sqrt(np.maximum(disc, 0.0))
        ok = moving & (disc > 0)
        take(np.where(ok, (-b - root) / safe_a, np.inf),
             np.where(ok, (-b + root) / safe_a, -np.inf))
    # a pure rotation never collides (the body is a cylinder)
    return np.where(moving, best, np.inf)


def _segment_square(px, py, dx, dy, x0, y0, c):
    """Distance from the segment p + t d, t in [0, 1], to the square (0 if they meet)."""
    t0, t1 = _rect_interval(px, py, dx, dy, x0, x0 + c, y0, y0 + c, False)
    meets = (t1 >= t0) & (t1 >= 0) & (t0 <= 1)
    best = np.minimum(_point_square(px, py, x0, y0, c), _point_square(px + dx, py + dy, x0, y0, c))
    a = dx * dx + dy * dy
    safe_a = np.where(a > 0, a, 1.0)
    for cx, cy in ((x0, y0), (x0 + c, y0), (x0, y0 + c), (x0 + c, y0 + c)):
        t = np.clip(((cx - px) * dx + (cy - py) * dy) / safe_a, 0.0, 1.0)
        best = np.minimum(best, np.hypot(px + t * dx - cx, py + t * dy - cy))
    return np.where(meets, 0.0, best)


# ------------------------------------------------------------------ one step, a walk
def execute(floor, pose, motion, radius, backoff=0.005, band=0.02, with_margin=True):
    """Execute motions (N, 3) from poses (N, 3). Returns (new pose (N, 3), stopped (N,),
    info {'contact': first-contact fraction (inf: none), 'margin': least clearance along
    the segment minus the radius, 'length': segment length})."""
    pose = np.asarray(pose, np.float64)
    target = compose(pose, np.asarray(motion, np.float64))
    delta = target[:, :2] - pose[:, :2]
    contact, margin = floor.sweep(pose[:, :2], delta, radius, band, with_margin)
    length = np.hypot(delta[:, 0], delta[:, 1])
    stopped = np.isfinite(contact)
    with np.errstate(divide="ignore", invalid="ignore"):
        back = np.where(length > 0, backoff / length, 0.0)
    f = np.where(stopped, np.maximum(np.where(stopped, contact, 0.0) - back, 0.0), 1.0)
    new = np.concatenate([pose[:, :2] + f[:, None] * delta, target[:, 2:]], 1)
    return new, stopped, {"contact": contact, "margin": margin, "length": length}


def policy(u, bumped, probs=(0.6, 0.2, 0.2)):
    """Forward / left / right by the uniforms u (N,) against `probs`; turn around after a bump."""
    c0, c1 = probs[0], probs[0] + probs[1]
    a = np.where(u < c0, FORWARD, np.where(u < c1, LEFT, RIGHT))
    return np.where(bumped, AROUND, a)


def reference_walks(height, cell, origin, starts, steps, *, floor_clearance=0.05, radius=0.18,
                    forward_m=0.25, turn_deg=10.0, around_deg=180.0, probs=(0.6, 0.2, 0.2),
                    noise="ans", uniforms=None, actions=None, rng=None, backoff=0.005,
                    record_margin=False, noise_data=None) -> dict:
    """N walks of `steps` steps from starts (N, 3), vectorised over walks.

    uniforms: optional (N, steps) policy uniforms; actions: optional (N, steps) actions
    to play instead of the policy; else uniforms are drawn from rng. noise: 'ans' or
    'none'. Returns {'pose', 'est_pose': (N, T, 3) at the start of each step, 'action',
    'collided': (N, T), 'final_pose', 'final_est_pose': (N, 3)} and, with
    record_margin, 'margin' and 'length' (N, T) of each step's segment (`execute`).
    """
    if noise not in ("ans", "none"):
        raise ValueError(f"reference_walks: noise 'ans' or 'none', got {noise!r}")
    floor = Floor(height, cell, origin, floor_clearance)
    rng = np.random.default_rng(0) if rng is None else rng
    cmd = commanded(forward_m, turn_deg, around_deg)
    mixtures = ans_mixtures(forward_m, turn_deg, around_deg, noise_data) if noise == "ans" else None
    pose = np.array(starts, np.float64).reshape(-1, 3)
    est = pose.copy()
    n = len(pose)
    bumped = np.zeros(n, bool)
    rec = {"pose": np.empty((n, steps, 3)), "est_pose": np.empty((n, steps, 3)),
           "action": np.empty((n, steps), np.int32), "collided": np.empty((n, steps), bool)}
    if record_margin:
        rec["margin"] = np.empty((n, steps))
        rec["length"] = np.empty((n, steps))
    for t in range(steps):
        rec["pose"][:, t] = pose
        rec["est_pose"][:, t] = est
        if actions is not None:
            action = np.asarray(actions)[:, t]
        else:
            u = rng.random(n) if uniforms is None else np.asarray(uniforms)[:, t]
            action = policy(u, bumped, probs)
        motion = cmd[action] if mixtures is None else sample_motion(rng, action, mixtures)
        pose_new, stopped, info = execute(floor, pose, motion, radius, backoff,
                                          with_margin=record_margin)
        bumped = stopped & (action == FORWARD)
        moved = np.where(bumped, 0.0, 1.0)
        est = compose(est, cmd[action] * np.stack([moved, moved, np.ones(n)], 1))
        pose = pose_new
        rec["action"][:, t] = action
        rec["collided"][:, t] = bumped
        if record_margin:
            rec["margin"][:, t] = info["margin"]
            rec["length"][:, t] = info["length"]
    rec["final_pose"], rec["final_est_pose"] = pose, est
    return rec


def scene_arrays(scene) -> dict:
    """The plain arrays of an unbatched crjax Scene that the reference needs (read by
    attribute; nothing of crjax is imported)."""
    return {"height": np.asarray(scene.height), "cell": float(np.asarray(scene.cell)),
            "origin": np.asarray(scene.origin, np.float64),
            "floor_clearance": float(np.asarray(scene.floor_clearance))}
