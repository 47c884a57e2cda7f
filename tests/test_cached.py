"""crjax.train.memo.cached, the one memoiser of compiled-function factories (train and
evaluate): one build per set of equal arguments, a TrainConfig by its canonical key."""
import dataclasses

from crjax.config import CameraConfig
from crjax.train.config import TrainConfig
from crjax.train.memo import cached


def test_cached_builds_once_per_equal_config_and_arguments():
    calls = []

    @cached
    def build(config, n, *, flag=False):
        calls.append((config, n, flag))
        return object()

    a, b = TrainConfig(), TrainConfig()
    assert a is not b and a == b
    f = build(a, 2)
    assert build(b, 2) is f and len(calls) == 1          # equal configs share the build
    assert build(a, 3) is not f                          # another positional argument
    assert build(a, 2, flag=True) is not f               # another keyword argument
    assert build(a, 2, flag=True) is build(b, 2, flag=True)
    assert build(dataclasses.replace(a, seed=a.seed + 1), 2) is not f  # another config
    assert len(calls) == 4


def test_cached_keys_other_arguments_by_value():
    calls = []

    @cached
    def build(camera, n):
        calls.append(camera)
        return object()

    cam = CameraConfig()
    f = build(cam, 4)
    assert build(CameraConfig(), 4) is f and len(calls) == 1
    assert build(dataclasses.replace(cam, width=cam.width * 2), 4) is not f
    assert len(calls) == 2


def test_cached_on_fields_shares_builds_and_refuses_other_fields():
    import pytest

    @cached(fields=("task", "model", "batch_frames"))
    def build(config, read=None):
        if read:
            getattr(config, read)
        return (config.batch_frames, config.model_config().kind)

    a = TrainConfig(batch_frames=8)
    b = dataclasses.replace(a, steps=10, lr_peak=1e-3, seed=5, log_every=3)
    assert build(a) is build(b) == (8, "remote")           # differ outside the fields
    assert build(dataclasses.replace(a, batch_frames=4)) == (4, "remote")
    with pytest.raises(AttributeError, match="'seed'"):
        build(a, read="seed")
    with pytest.raises(AttributeError, match="'replay_config'"):  # needs the replay field
        build(a, read="replay_config")

    @cached(fields=("task", "steps"))
    def outer(config):
        return inner(config)

    @cached(fields=("task",))
    def inner(config):
        return config.task

    @cached(fields=("task", "seed"))
    def wider(config):
        return config.seed

    assert outer(a) == "remote"                                # a view of a narrower view
    with pytest.raises(AttributeError, match="'seed'"):
        cached(fields=("task",))(lambda c: wider(c))(a)        # it cannot widen it
