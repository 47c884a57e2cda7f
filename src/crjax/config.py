"""Typed, frozen configuration with field-named validation errors.

Static settings that fix array shapes (image size, steps, walks) live in frozen
dataclasses; `WalkConfig.params()` turns the numeric settings into a traced
`WalkParams` pytree so a sweep can vmap over them.
"""
from __future__ import annotations

import dataclasses
import functools
import json
import math
from importlib import resources

from crjax.checks import ConfigError, checker


@functools.lru_cache(maxsize=1)
def noise_data() -> dict:
    """The packaged noise-model numbers (a copy of shared/data/noise_models.json), which
    `crjax.sim.noise` turns into arrays and `AgentConfig` validates names against."""
    text = resources.files("crjax").joinpath("data/noise_models.json").read_text()
    return json.loads(text)


def pyrobot_models() -> dict:
    """{robot: {controller: model}} of the habitat-sim PyRobot noise models."""
    return noise_data()["habitat_pyrobot"]["models"]


ACTION_NAMES = ("forward", "turn_left", "turn_right", "turn_around")
FORWARD, TURN_LEFT, TURN_RIGHT, TURN_AROUND = range(4)
NOISE_MODELS = ("ans", "pyrobot", "none")
ODOMETRY_MODELS = ("commanded", "ans")
POLICIES = ("random", "rotation_heavy", "laser")


_check = checker()


def _positive(field: str, value: float) -> None:
    _check(isinstance(value, (int, float)) and math.isfinite(value) and value > 0, field,
           "must be a positive finite number", value)


@dataclasses.dataclass(frozen=True)
class CameraConfig:
    """Pinhole RGB-D camera on the agent.

    width, height: image size in pixels (32..256 each).
    hfov_deg: horizontal field of view in degrees; pixels are square.
    height_m: camera height above the floor (m). pitch_deg: rotation about the camera's
    x axis, negative looks down. max_depth: rays travel at most this far (m).
    """

    width: int = 64
    height: int = 64
    hfov_deg: float = 90.0
    height_m: float = 1.5
    pitch_deg: float = 0.0
    max_depth: float = 10.0

    def __post_init__(self):
        for f in ("width", "height"):
            v = getattr(self, f)
            _check(isinstance(v, int) and 32 <= v <= 256, f"camera.{f}",
                   "must be an integer number of pixels in [32, 256]", v)
        _check(isinstance(self.hfov_deg, (int, float)) and 1.0 <= self.hfov_deg <= 170.0,
               "camera.hfov_deg", "must be in [1, 170] degrees", self.hfov_deg)
        _positive("camera.height_m", self.height_m)
        _check(isinstance(self.pitch_deg, (int, float)) and -80.0 <= self.pitch_deg <= 80.0,
               "camera.pitch_deg", "must be in [-80, 80] degrees", self.pitch_deg)
        _positive("camera.max_depth", self.max_depth)


@dataclasses.dataclass(frozen=True)
class AgentConfig:
    """The agent's body and action space (the paper's Sec. 4.1 by default).

    radius: cylinder radius (m). forward_m: commanded forward step (m).
    turn_deg: commanded left/right turn (degrees; 45 for the egocentric data).
    around_deg: the turn-around action's rotation (degrees).
    noise: actuation noise model, one of 'ans' (Active Neural SLAM LoCoBot mixtures),
    'pyrobot' (habitat-sim truncated Gaussians), 'none'.
    pyrobot_robot / pyrobot_controller / noise_multiplier: choose the pyrobot model.
    odometry: 'commanded' (dead reckoning from the commanded motion, the paper's setting)
    or 'ans' (true relative motion plus the ANS odometry mixtures x odometry_noise).
    """

    radius: float = 0.18
    forward_m: float = 0.25
    turn_deg: float = 10.0
    around_deg: float = 180.0
    noise: str = "ans"
    pyrobot_robot: str = "LoCoBot"
    pyrobot_controller: str = "ILQR"
    noise_multiplier: float = 1.0
    odometry: str = "commanded"
    odometry_noise: float = 1.0
    collision_resolution: float = 0.01
    sweep_spacing: float = 0.05

    def __post_init__(self):
        _positive("agent.radius", self.radius)
        _positive("agent.forward_m", self.forward_m)
        _positive("agent.turn_deg", self.turn_deg)
        _check(isinstance(self.turn_deg, (int, float)) and self.turn_deg < 180.0,
               "agent.turn_deg", "must be below 180 degrees", self.turn_deg)
        _positive("agent.around_deg", self.around_deg)
        _check(self.noise in NOISE_MODELS, "agent.noise",
               f"unknown noise model; choose one of {NOISE_MODELS}", self.noise)
        _check(self.odometry in ODOMETRY_MODELS, "agent.odometry",
               f"unknown odometry model; choose one of {ODOMETRY_MODELS}", self.odometry)
        _check(isinstance(self.noise_multiplier, (int, float)) and self.noise_multiplier >= 0,
               "agent.noise_multiplier", "must be >= 0", self.noise_multiplier)
        _check(isinstance(self.odometry_noise, (int, float)) and self.odometry_noise >= 0,
               "agent.odometry_noise", "must be >= 0", self.odometry_noise)
        _positive("agent.collision_resolution", self.collision_resolution)
        _positive("agent.sweep_spacing", self.sweep_spacing)
        if self.noise == "pyrobot":
            robots = pyrobot_models()
            _check(self.pyrobot_robot in robots, "agent.pyrobot_robot",
                   f"unknown robot; choose one of {sorted(robots)}", self.pyrobot_robot)
            ctrls = robots[self.pyrobot_robot]
            _check(self.pyrobot_controller in ctrls, "agent.pyrobot_controller",
                   f"unknown controller for {self.pyrobot_robot}; choose one of {sorted(ctrls)}",
                   self.pyrobot_controller)


@dataclasses.dataclass(frozen=True)
class WalkConfig:
    """A batch of random walks.

    steps: steps per walk (500 in the paper). walks_per_scene: walks in each scene (10).
    policy: 'random' (forward/left/right with `probs`, turn around after a collision),
    'rotation_heavy' (same with probs (0.2, 0.4, 0.4)) or 'laser' (always forward, turn
    around after a collision). probs: (p_forward, p_left, p_right), summing to 1.
    render: also return RGB-D images for every step (memory: steps x H x W x 4 bytes).
    """

    steps: int = 500
    walks_per_scene: int = 10
    policy: str = "random"
    probs: tuple[float, float, float] = (0.6, 0.2, 0.2)
    agent: AgentConfig = dataclasses.field(default_factory=AgentConfig)
    camera: CameraConfig = dataclasses.field(default_factory=CameraConfig)
    render: bool = False

    def __post_init__(self):
        _check(isinstance(self.steps, int) and self.steps >= 1, "walk.steps",
               "must be a positive integer", self.steps)
        _check(isinstance(self.walks_per_scene, int) and self.walks_per_scene >= 1,
               "walk.walks_per_scene", "must be a positive integer", self.walks_per_scene)
        _check(self.policy in POLICIES, "walk.policy",
               f"unknown policy; choose one of {POLICIES}", self.policy)
        p = tuple(float(x) for x in self.probs)
        _check(len(p) == 3 and all(math.isfinite(x) and x >= 0 for x in p), "walk.probs",
               "must be three non-negative probabilities (forward, left, right)", self.probs)
        _check(abs(sum(p) - 1.0) < 1e-6, "walk.probs", "must sum to 1", self.probs)
        object.__setattr__(self, "probs", p)

    @staticmethod
    def egocentric(**kw) -> "WalkConfig":
        """The egocentric-data variant: +/-45 degree turns."""
        agent = kw.pop("agent", AgentConfig())
        return WalkConfig(agent=dataclasses.replace(agent, turn_deg=45.0), **kw)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @staticmethod
    def from_dict(d: dict) -> "WalkConfig":
        d = dict(d)
        known = {f.name for f in dataclasses.fields(WalkConfig)}
        unknown = set(d) - known
        if unknown:
            raise ConfigError(f"walk: unknown fields {sorted(unknown)}")
        if "agent" in d:
            d["agent"] = AgentConfig(**d["agent"])
        if "camera" in d:
            d["camera"] = CameraConfig(**d["camera"])
        if "probs" in d:
            d["probs"] = tuple(d["probs"])
        return WalkConfig(**d)
