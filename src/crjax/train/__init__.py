"""Training: `crjax.train.train_and_evaluate(config, data_dir, workdir)` / `crjax train`.

    from crjax.train import TrainConfig, train_and_evaluate
    cfg = TrainConfig.load("experiments/configs/remote_classification_cpu.json")
    summary = train_and_evaluate(cfg, "data", "out/train/remote_cls")
"""
from .config import TrainConfig  # noqa: F401
from .loop import TrainError, evaluate, train_and_evaluate  # noqa: F401
from .step import init_state, make_train_step, schedule  # noqa: F401
