"""crjax.train.step.cached, the one memoiser of compiled-function factories (train and
evaluate): one build per set of equal arguments, a TrainConfig by its canonical key."""
import dataclasses

from crjax.config import CameraConfig
from crjax.train.config import TrainConfig
from crjax.train.step import cached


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
