"""Networks of Collision Replay (flax.linen) and their losses.

    from crjax.models import ModelConfig, make_model, init_params
    cfg = ModelConfig(kind="remote", base_width=16, fpn_dim=32, mlp=(64, 64))
    model = make_model(cfg)
    variables = init_params(cfg, jax.random.key(0))          # {"params": ...}
    out = model.apply(variables, images, pixel, heading, depth)

`init_params` returns the full variables dict: {"params"} with GroupNorm, {"params",
"batch_stats"} with BatchNorm (train with ``mutable=["batch_stats"]``).
"""
from __future__ import annotations

import jax
import jax.numpy as jnp

from . import losses  # noqa: F401
from .config import ModelConfig
from .depth import DepthModel
from .egocentric import EgocentricModel
from .fpn import FPN
from .initialize import variables_like
from .pifu import RemoteModel
from .resnet import ResNet
from .supervised import SupervisedModel

__all__ = ["ModelConfig", "make_model", "init_params", "RemoteModel", "EgocentricModel",
           "SupervisedModel", "DepthModel", "ResNet", "FPN", "losses"]

_MODELS = {"remote": RemoteModel, "egocentric": EgocentricModel,
           "supervised": SupervisedModel, "depth": DepthModel}


def make_model(config: ModelConfig):
    """The flax module `config.kind` names, built from `config`."""
    return _MODELS[config.kind](config)


def dummy_inputs(config: ModelConfig, image_shape=None, points: int = 1) -> tuple:
    """Zero inputs of the right shapes for `init` / `eval_shape`: (images,), for an
    egocentric model that hears (images, echo), or, for the remote model, (images,
    pixel, heading, depth) with `points` points per image."""
    shape = _image_shape(config, image_shape)
    images = jnp.zeros(shape, jnp.uint8)
    if config.kind == "egocentric" and config.sensor != "rgb":
        from crjax.echo.features import feature_shape

        return images, jnp.zeros((shape[0],) + feature_shape(), jnp.float32)
    if config.kind != "remote":
        return (images,)
    b = shape[0]
    pixel = jnp.full((b, points, 2), 0.5, jnp.float32)
    return images, pixel, jnp.zeros((b, points), jnp.float32), jnp.ones((b, points),
                                                                          jnp.float32)


def init_params(model_config: ModelConfig, key, image_shape=None) -> dict:
    """Initial variables of `make_model(model_config)`.

    Returns a dict of nested dicts of jax arrays, the same structure as
    ``make_model(model_config).init(key, ...)``, drawn from the same distributions but
    from one random draw (`crjax.models.initialize`: compiles in well under a second
    instead of tens of seconds).
    image_shape: (H, W) or (B, H, W, 3); None -> (1, *model_config.image_size, 3). The
    parameters do not depend on it (convolutions are size-agnostic), only the check that
    the image size suits the encoder's stride does.
    """
    model = make_model(model_config)
    inputs = dummy_inputs(model_config, image_shape)
    shapes = jax.eval_shape(lambda k: model.init(k, *inputs, train=False), key)
    return variables_like(shapes, key)


def _image_shape(config: ModelConfig, image_shape) -> tuple[int, int, int, int]:
    if image_shape is None:
        image_shape = config.image_size
    image_shape = tuple(int(v) for v in image_shape)
    if len(image_shape) == 2:
        image_shape = (1, *image_shape, 3)
    if len(image_shape) != 4 or image_shape[3] != 3:
        raise ValueError(f"image_shape must be (H, W) or (B, H, W, 3), got {image_shape}")
    s = config.total_stride
    if image_shape[1] % s or image_shape[2] % s:
        raise ValueError(f"image size {image_shape[1:3]} is not a multiple of the "
                         f"encoder's total stride {s}")
    return image_shape
