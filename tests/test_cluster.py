"""Multi-process runs (`crjax.cluster`): the settings, and real processes on this machine
with a coordinator on localhost (training, a lost process, data generation)."""
import json
import os
import signal
import time

import jax
import numpy as np
import pytest

from crjax import cluster
from crjax.cluster import ClusterError, Settings, free_port, host_devices, settings
from helpers import eval_data, shared_remote_run, tiny
from multiproc import Procs, cluster_env

PYTHON_RUNS = """
import json, sys
from pathlib import Path

from crjax import cluster

cluster.join(cluster.settings(), heartbeat_s=20)   # CRJAX_* from the environment, if any
import jax
import numpy as np

from crjax.train import TrainConfig, train_and_evaluate

cfg = TrainConfig.from_dict(json.load(open(sys.argv[1])))
data, out = sys.argv[2], Path(sys.argv[3])
if len(sys.argv) > 4:  # also write a dataset
    from crjax.config import WalkConfig
    from crjax.datasets import dataset

    args = json.loads(sys.argv[4])
    dataset.generate(out / "data", **args["data"], config=WalkConfig(**args["walks"]),
                     progress=False)
run = train_and_evaluate(cfg, data, out / "run", progress=False, tensorboard=False)
if cluster.is_main():
    np.savez(out / "params.npz", *[np.asarray(x) for x in jax.tree.leaves(
        jax.device_get(run["state"].params))])
print("processes", run["processes"], "devices", run["devices"], flush=True)
if len(sys.argv) > 5:  # then `crjax train` of a run too long to finish (killed)
    from crjax.cli import main

    sys.exit(main(["train", "--config", sys.argv[5], "--data", data, "--workdir",
                   str(out / "long"), "--no-progress"]))
"""
# a small dataset of 6 chunks (one scene each): 3 for each of two processes
SMALL_DATA = {"splits": {"train": 3, "val": 1, "test": 2}, "grid": [64, 64],
              "scenes_per_chunk": 1}
SMALL_WALKS = {"steps": 40, "walks_per_scene": 2}


# ------------------------------------------------------------------ settings
def test_settings_come_from_flags_then_environment_then_launcher():
    env = {"CRJAX_COORDINATOR": "10.0.0.1:1234", "CRJAX_NUM_PROCESSES": "4",
           "CRJAX_PROCESS_ID": "3", "SLURM_PROCID": "1", "SLURM_NTASKS": "8",
           "SLURM_STEP_NUM_TASKS": "8"}
    assert settings("localhost:99", 2, 1, environ=env) == Settings(
        2, 1, "localhost:99", "the command-line flags", 2, 1)  # both on this machine
    assert settings(environ=env) == Settings(4, 3, "10.0.0.1:1234", ", ".join(cluster.ENV), 1)
    slurm = {k: v for k, v in env.items() if k.startswith("SLURM")}
    assert settings(environ={**slurm, "SLURM_STEP_NUM_NODES": "2"}) == Settings(
        8, 1, None, "slurm", 4)
    assert settings(environ={"OMPI_COMM_WORLD_SIZE": "2", "OMPI_COMM_WORLD_RANK": "1",
                             "OMPI_COMM_WORLD_LOCAL_SIZE": "2", "OMPI_COMM_WORLD_LOCAL_RANK": "1"}
                    ) == Settings(2, 1, None, "ompi", 2, 1)
    assert settings(environ={**slurm, "SLURM_STEP_NUM_NODES": "2", "SLURM_LOCALID": "1"}
                    ).local_rank == 1
    assert settings(environ={}) is None
    assert settings(environ={"SLURM_PROCID": "0", "SLURM_STEP_NUM_TASKS": "1"}) is None
    # a job's batch script (outside srun): the job's task count, but no step of tasks
    assert settings(environ={"SLURM_JOB_ID": "7", "SLURM_PROCID": "0", "SLURM_NTASKS": "8",
                             "SLURM_NNODES": "2"}) is None
    assert settings("localhost:99", 1, 0, environ=env) is None  # one process: no cluster
    assert host_devices(None, 8) == 8
    assert host_devices(Settings(2, 0, "localhost:1", "flags", 2), 8) == 4
    assert host_devices(Settings(4, 0, "localhost:1", "flags", 4), 2) == 1


def test_processes_sharing_a_machine_take_a_slice_of_its_cores_each():
    """`pin_cores` in a child of its own (it binds the calling process): rank r of n
    processes on this machine gets the r-th of n equal slices of the cores; a process a
    launcher has bound already, and a process alone on its machine, are left as they are;
    `unpin` gives back the cores the process started with (for the one it starts next)."""
    import subprocess
    import sys

    code = ("import os, sys; from crjax.cluster import Settings, pin_cores, unpin; "
            "n, r = int(sys.argv[1]), int(sys.argv[2]); "
            "print(pin_cores(Settings(n, r, 'localhost:1', 'test', n, r)), "
            "sorted(os.sched_getaffinity(0)), end=' '); unpin(); "
            "print(sorted(os.sched_getaffinity(0)))")

    def child(n, r, bound=None):
        pre = (lambda: os.sched_setaffinity(0, bound)) if bound else None
        out = subprocess.run([sys.executable, "-c", code, str(n), str(r)], capture_output=True,
                             text=True, check=True, preexec_fn=pre).stdout
        return out.strip()

    cores = sorted(os.sched_getaffinity(0))
    if len(cores) < 2 or len(cores) < (os.cpu_count() or 0):
        pytest.skip("needs 2 cores and a process bound to none of them")
    k = len(cores) // 2
    assert child(2, 1) == f"{cores[k:2 * k]} {cores[k:2 * k]} {cores}"
    assert child(2, 0) == f"{cores[:k]} {cores[:k]} {cores}"
    assert child(1, 0) == f"None {cores} {cores}"
    assert child(2, 1, bound={cores[0]}) == f"None {[cores[0]]} {[cores[0]]}"
    assert child(len(cores) + 1, 0) == f"None {cores} {cores}"
    assert child(2, 2) == f"None {cores} {cores}"  # a local rank beyond the estimate


@pytest.mark.parametrize("args, env, message", [
    (("localhost:99", 2, None), {}, "both the number of processes and"),
    ((None, 2, 0), {}, "needs the coordinator's HOST:PORT"),
    (("localhost", 2, 0), {}, "HOST:PORT with a port"),
    (("localhost:99", 2, 2), {}, "process id must be in 0..1"),
    (("localhost:99", 0, 0), {}, "must be >= 1"),
    ((None, None, None), {"CRJAX_NUM_PROCESSES": "two", "CRJAX_PROCESS_ID": "0",
                          "CRJAX_COORDINATOR": "h:1"}, "must be an integer"),
    ((None, None, None), {"SLURM_PROCID": "0", "SLURM_STEP_NUM_TASKS": "x"},
     "SLURM_STEP_NUM_TASKS"),
])
def test_bad_settings_name_the_problem(args, env, message):
    with pytest.raises(ClusterError, match=message):
        settings(*args, environ=env)


def test_cli_refuses_bad_settings_before_starting(capsys):
    from crjax.cli import main

    assert main(["train", "--config", "x.json", "--num-processes", "2",
                 "--process-id", "0"]) == 2
    assert "needs the coordinator's HOST:PORT" in capsys.readouterr().err
    assert main(["paper", "out", "--train-only", "--report-only"]) == 2
    assert "--train-only and --report-only exclude each other" in capsys.readouterr().err


def test_process_0_evaluates_the_paper_alone_with_the_same_arguments():
    """What process 0 of a multi-process `crjax paper` runs once the suite is trained:
    its own arguments without the multi-process flags (abbreviated or with =), as one
    process whatever the environment says."""
    from crjax.cli import _alone_argv, build_parser

    argv = ["paper", "out/p", "--scale", "tiny", "--coord=localhost:1", "--num-proc", "2",
            "--runs", "cls,l1", "--process-id=1", "--heartbeat-timeout", "9", "--no-progress"]
    alone = _alone_argv(argv)
    assert alone == ["paper", "out/p", "--scale", "tiny", "--runs", "cls,l1",
                     "--no-progress", "--num-processes", "1", "--process-id", "0"]
    a, b = vars(build_parser().parse_args(argv)), vars(build_parser().parse_args(alone))
    cluster_flags = {"coordinator", "num_processes", "process_id", "heartbeat_timeout"}
    assert {k: v for k, v in a.items() if k not in cluster_flags} == \
        {k: v for k, v in b.items() if k not in cluster_flags}
    env = {"CRJAX_COORDINATOR": "h:1", "CRJAX_NUM_PROCESSES": "2", "CRJAX_PROCESS_ID": "1",
           "SLURM_NTASKS": "4", "SLURM_STEP_NUM_TASKS": "4", "SLURM_PROCID": "3"}
    assert settings(b["coordinator"], b["num_processes"], b["process_id"], environ=env) is None


# ------------------------------------------------------------------ training
def _leaves(path):
    z = np.load(path)
    return [z[f"arr_{i}"] for i in range(len(z.files))]


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return eval_data(tmp_path_factory)  # read only, shared with the evaluation tests


def _latest_checkpoint(workdir) -> int:
    d = workdir / "checkpoints"
    return max((int(p.name) for p in d.iterdir() if p.name.isdigit()), default=0) \
        if d.is_dir() else 0


def _files(root) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


def _kill_when_checkpointed(procs, ps, workdir, step: int) -> tuple[int, str, float]:
    """Wait for checkpoint `step` of `workdir`, SIGKILL process 1; (process 0's status,
    its stderr, seconds it took to stop)."""
    end = time.monotonic() + 400
    while _latest_checkpoint(workdir) < step and time.monotonic() < end \
            and ps[0].poll() is None:
        time.sleep(0.2)
    assert _latest_checkpoint(workdir) >= step, procs.output(ps[0])[1][-3000:]
    os.killpg(ps[1].pid, signal.SIGKILL)
    t0 = time.monotonic()
    (status, _, err), = procs.wait(timeout=60, procs=[ps[0]])
    return status, err, time.monotonic() - t0


def test_two_processes_train_as_one_write_its_dataset_and_stop_when_one_is_lost(
        data_dir, tmp_path, tmp_path_factory):
    """Two processes of one device each, on a localhost coordinator:
    1. write a dataset (each every other chunk, process 0 the manifest) byte for byte as
       one process writes it;
    2. train to the parameters of one process with one device (the evaluation tests'
       shared run of the same config), to within 1e-6: the batch is split between the
       two, whose sums over it differ from one device's in the last bits (3e-8 after 3
       steps measured, while the steps move the parameters by 3e-4; against one process
       with two devices, 6e-8 after 6 steps, checked by hand: docs/cluster.md,
       "The same results"); process 0 alone logs;
    3. then run `crjax train`; killing process 1 (SIGKILL) makes process 0 stop within
       the heartbeat timeout with a clear error, and the run resumes in one process of
       one device (this one: another process and device count) from the last
       checkpoint."""
    import sys

    from crjax.config import WalkConfig
    from crjax.datasets import dataset
    from crjax.evaluate.runs import load_run
    from crjax.train import train_and_evaluate

    cfg_file, long_file = tmp_path / "tiny.json", tmp_path / "long.json"
    cfg_file.write_text(json.dumps(tiny().to_dict()))
    long = tiny(steps=100000, checkpoint_every=2)
    long_file.write_text(json.dumps(long.to_dict()))
    mp = tmp_path / "mp"
    mp.mkdir()
    script = [sys.executable, "-c", PYTHON_RUNS, str(cfg_file), str(data_dir)]
    data_args = json.dumps({"data": SMALL_DATA, "walks": SMALL_WALKS})
    port = free_port()
    with Procs() as procs:
        ps = [procs.start(script + [str(mp), data_args, str(long_file)], devices=1,
                          **cluster_env(port, i)) for i in range(2)]
        dataset.generate(tmp_path / "data1", **SMALL_DATA, config=WalkConfig(**SMALL_WALKS),
                         progress=False)  # meanwhile, in this process
        ref = load_run(shared_remote_run(tmp_path_factory))[1]  # 1 process, 1 device
        status, err, waited = _kill_when_checkpointed(procs, ps, mp / "long", 4)
        out0 = procs.output(ps[0])[0]
    # 1. the dataset
    a, b = _files(tmp_path / "data1"), _files(mp / "data")
    assert len(a) == 8 and a.keys() == b.keys()  # 6 chunks, manifest, FORMAT.md
    for k in a:
        assert a[k] == b[k], k
    # 2. the training
    assert "processes 2 devices 2" in out0
    for x, y in zip(_leaves(mp / "params.npz"), jax.tree.leaves(ref.params), strict=True):
        np.testing.assert_allclose(x, np.asarray(y), rtol=0, atol=1e-6)
    restored = load_run(mp / "run")[1]  # the checkpoint of two processes, in this one
    for x, y in zip(_leaves(mp / "params.npz"), jax.tree.leaves(restored.params), strict=True):
        np.testing.assert_array_equal(x, np.asarray(y))  # bit for bit: the state saved
    log = [json.loads(x) for x in (mp / "run" / "metrics.jsonl").open()]
    assert [r["step"] for r in log if r["kind"] == "train"] == list(range(1, 7))
    assert (mp / "run" / "final.json").exists()  # process 0 logged, once
    # 3. the lost process: crjax's error at its next collective, or, when process 0 was
    # waiting at a checkpoint's barrier, JAX's own after the 20 s heartbeat timeout
    assert status != 0 and waited < 50, err[-3000:]
    last = [x for x in err.splitlines() if x.startswith("error:")]
    if status == 2:
        assert len(last) == 1 and "process 0 of 2 lost the others" in last[0], err[-3000:]
        assert "start every process again to resume" in last[0]
    else:
        assert "This most likely indicates that another task died" in err, err[-3000:]
    wd, latest = mp / "long", _latest_checkpoint(mp / "long")
    before = [x for x in (wd / "metrics.jsonl").read_text().splitlines()
              if json.loads(x)["step"] <= latest]
    assert len(jax.devices()) == 1
    res = train_and_evaluate(long, data_dir, wd, progress=False, tensorboard=False,
                             stop_after=latest + 2)
    assert res["processes"] == 1 and int(res["state"].step) == latest + 2
    lines = (wd / "metrics.jsonl").read_text().splitlines()
    assert lines[:len(before)] == before  # the first run's log up to its checkpoint, kept
    steps = [json.loads(x)["step"] for x in lines]
    assert steps == list(range(1, latest + 3))  # resumed at latest + 1, not from the start
    assert _latest_checkpoint(wd) == latest + 2
