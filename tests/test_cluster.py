"""Multi-process runs (`crjax.cluster`): the settings, and real processes on this machine
with a coordinator on localhost (training, a lost process, data generation)."""
import json
import os
import signal
import time

import jax
import numpy as np
import pytest
from helpers import eval_data, tiny
from multiproc import Procs, crjax

from crjax import cluster
from crjax.cluster import ClusterError, Settings, free_port, host_devices, settings

PYTHON_RUNS = """
import json, shutil, sys
from pathlib import Path

from crjax import cluster

cluster.join(cluster.settings(), heartbeat_s=30)   # CRJAX_* from the environment, if any
import jax
import numpy as np

from crjax.train import TrainConfig, train_and_evaluate

cfg = TrainConfig.from_dict(json.load(open(sys.argv[1])))
data, out, which = sys.argv[2], Path(sys.argv[3]), sys.argv[4]


def save(name, tree):
    if cluster.is_main():
        np.savez(out / name, *[np.asarray(x) for x in jax.tree.leaves(jax.device_get(tree))])


if which == "resume":  # stop at step 3, resume a copy to the end
    part = train_and_evaluate(cfg, data, out / "part", progress=False, stop_after=3)
    save("saved.npz", part["state"])
    cluster.on_main(lambda: shutil.copytree(out / "part", out / "resumed"))
    run = train_and_evaluate(cfg, data, out / "resumed", progress=False, tensorboard=False,
                             stop_after=cfg.steps)
    save("resumed.npz", run["state"].params)
run = train_and_evaluate(cfg, data, out / "full", progress=False, tensorboard=False)
save("full.npz", run["state"].params)
print("processes", run["processes"], "devices", run["devices"])
"""


# ------------------------------------------------------------------ settings
def test_settings_come_from_flags_then_environment_then_launcher():
    env = {"CRJAX_COORDINATOR": "10.0.0.1:1234", "CRJAX_NUM_PROCESSES": "4",
           "CRJAX_PROCESS_ID": "3", "SLURM_PROCID": "1", "SLURM_NTASKS": "8"}
    assert settings("localhost:99", 2, 1, environ=env) == Settings(
        2, 1, "localhost:99", "the command-line flags", 2)  # both on this machine
    assert settings(environ=env) == Settings(4, 3, "10.0.0.1:1234", ", ".join(cluster.ENV), 1)
    slurm = {k: v for k, v in env.items() if k.startswith("SLURM")}
    assert settings(environ={**slurm, "SLURM_STEP_NUM_NODES": "2"}) == Settings(
        8, 1, None, "slurm", 4)
    assert settings(environ={"OMPI_COMM_WORLD_SIZE": "2", "OMPI_COMM_WORLD_RANK": "1",
                             "OMPI_COMM_WORLD_LOCAL_SIZE": "2"}) == Settings(2, 1, None, "ompi", 2)
    assert settings(environ={}) is None
    assert settings(environ={"SLURM_PROCID": "0", "SLURM_NTASKS": "1"}) is None
    assert settings("localhost:99", 1, 0, environ=env) is None  # one process: no cluster
    assert host_devices(None, 8) == 8
    assert host_devices(Settings(2, 0, "localhost:1", "flags", 2), 8) == 4
    assert host_devices(Settings(4, 0, "localhost:1", "flags", 4), 2) == 1


@pytest.mark.parametrize("args, env, message", [
    (("localhost:99", 2, None), {}, "both the number of processes and"),
    ((None, 2, 0), {}, "needs the coordinator's HOST:PORT"),
    (("localhost", 2, 0), {}, "HOST:PORT with a port"),
    (("localhost:99", 2, 2), {}, "process id must be in 0..1"),
    (("localhost:99", 0, 0), {}, "must be >= 1"),
    ((None, None, None), {"CRJAX_NUM_PROCESSES": "two", "CRJAX_PROCESS_ID": "0",
                          "CRJAX_COORDINATOR": "h:1"}, "must be an integer"),
    ((None, None, None), {"SLURM_PROCID": "0", "SLURM_NTASKS": "x"}, "SLURM_NTASKS"),
])
def test_bad_settings_name_the_problem(args, env, message):
    with pytest.raises(ClusterError, match=message):
        settings(*args, environ=env)


def test_cli_refuses_bad_settings_before_starting(capsys):
    from crjax.cli import main

    assert main(["train", "--config", "x.json", "--num-processes", "2",
                 "--process-id", "0"]) == 2
    assert "needs the coordinator's HOST:PORT" in capsys.readouterr().err
    assert main(["paper", "out", "--coordinator", "localhost:1", "--num-processes", "2",
                 "--process-id", "0"]) == 2
    assert "crjax paper runs as one process" in capsys.readouterr().err


# ------------------------------------------------------------------ training
def _leaves(path):
    z = np.load(path)
    return [z[f"arr_{i}"] for i in range(len(z.files))]


def _cluster_env(port: int, i: int, n: int = 2) -> dict:
    return {"CRJAX_COORDINATOR": f"localhost:{port}", "CRJAX_NUM_PROCESSES": str(n),
            "CRJAX_PROCESS_ID": str(i)}


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    return eval_data(tmp_path_factory)  # read only, shared with the evaluation tests


def test_two_processes_train_as_one_process_with_two_devices(data_dir, tmp_path):
    """Two processes of one device each (batch split between them) end with the parameters
    of one process with two devices, bit for bit, and resume from their own checkpoint
    to the same; the checkpoint restores exactly into one process of one device, which
    resumes it to those parameters (to within 1e-6: its unsharded reductions differ from
    the two devices' in the last bits, 6e-8 measured, while the 3 steps move them 3e-4)."""
    from crjax.train import train_and_evaluate
    from crjax.train.loop import checkpoint_manager, restore_checkpoint, run_record

    cfg = tiny(checkpoint_every=3)
    cfg_file = tmp_path / "tiny.json"
    cfg_file.write_text(json.dumps(cfg.to_dict()))
    (tmp_path / "mp").mkdir()
    (tmp_path / "one").mkdir()
    script = ["-c", PYTHON_RUNS, str(cfg_file), str(data_dir)]
    import sys

    port = free_port()
    with Procs() as procs:
        for i in range(2):
            procs.start([sys.executable, *script, str(tmp_path / "mp"), "resume"], devices=1,
                        **_cluster_env(port, i))
        procs.start([sys.executable, *script, str(tmp_path / "one"), "full"], devices=2)
        results = procs.wait(timeout=600)
    for status, out, err in results:
        assert status == 0, err[-3000:]
    assert [r[1].split()[-4:] for r in results] == [["processes", "2", "devices", "2"]] * 2 + [
        ["processes", "1", "devices", "2"]]
    full = _leaves(tmp_path / "mp" / "full.npz")
    for a, b, c in zip(full, _leaves(tmp_path / "one" / "full.npz"),
                       _leaves(tmp_path / "mp" / "resumed.npz"), strict=True):
        np.testing.assert_array_equal(a, b)  # 2 processes == 1 process with 2 devices
        np.testing.assert_array_equal(a, c)  # resumed == uninterrupted, 2 processes
    log = [json.loads(x) for x in (tmp_path / "mp" / "full" / "metrics.jsonl").open()]
    assert [r["step"] for r in log if r["kind"] == "train"] == list(range(1, cfg.steps + 1))
    assert (tmp_path / "mp" / "full" / "final.json").exists()  # process 0 logged, once

    assert len(jax.devices()) == 1
    wd = tmp_path / "mp" / "part"
    mngr = checkpoint_manager(wd, cfg)
    restored = restore_checkpoint(mngr, cfg, run_record(cfg, data_dir), 3)
    mngr.close()
    for x, y in zip(_leaves(tmp_path / "mp" / "saved.npz"), jax.tree.leaves(restored),
                    strict=True):
        np.testing.assert_array_equal(x, np.asarray(y))  # step, params, optimiser state
    out = train_and_evaluate(cfg, data_dir, wd, progress=False, tensorboard=False,
                             stop_after=cfg.steps)
    assert int(out["state"].step) == cfg.steps and out["processes"] == 1
    assert "val" not in out and not (wd / "final.json").exists()  # stop_after: no final eval
    for x, y in zip(full, jax.tree.leaves(jax.device_get(out["state"].params)), strict=True):
        np.testing.assert_allclose(y, x, rtol=0, atol=1e-6)


def _latest_checkpoint(workdir) -> int:
    d = workdir / "checkpoints"
    return max((int(p.name) for p in d.iterdir() if p.name.isdigit()), default=0) \
        if d.is_dir() else 0


def test_a_lost_process_stops_the_other_and_a_rerun_resumes(data_dir, tmp_path):
    """`crjax train` in two processes; killing one (SIGKILL) makes the other stop within
    seconds with one clear error line; the same command in one process (another process
    count) resumes from the last checkpoint."""
    cfg_file = tmp_path / "long.json"
    cfg_file.write_text(json.dumps(tiny(steps=100000, checkpoint_every=2).to_dict()))
    wd = tmp_path / "run"
    train = crjax("train", "--config", str(cfg_file), "--data", str(data_dir),
                  "--workdir", str(wd), "--no-progress")
    port = free_port()
    with Procs() as procs:
        ps = [procs.start(train + ["--coordinator", f"localhost:{port}", "--num-processes",
                                   "2", "--process-id", str(i), "--heartbeat-timeout", "20"])
              for i in range(2)]
        end = time.monotonic() + 400
        while _latest_checkpoint(wd) < 4 and time.monotonic() < end and ps[0].poll() is None:
            time.sleep(0.2)
        assert _latest_checkpoint(wd) >= 4, procs.output(ps[0])[1][-3000:]
        os.killpg(ps[1].pid, signal.SIGKILL)
        t0 = time.monotonic()
        (status, out, err), = procs.wait(timeout=60, procs=[ps[0]])
        waited = time.monotonic() - t0
    assert status == 2, err[-3000:]
    assert waited < 30
    last = [x for x in err.splitlines() if x.startswith("error:")]
    assert len(last) == 1 and "process 0 of 2 lost the others" in last[0], err[-3000:]
    assert "start every process again to resume" in last[0]

    latest = _latest_checkpoint(wd)
    before = [x for x in (wd / "metrics.jsonl").read_text().splitlines()
              if json.loads(x)["step"] <= latest]
    with Procs() as procs:  # the same command, one process of two devices
        procs.start(train + ["--stop-after", str(latest + 2)], devices=2)
        (status, out, err), = procs.wait(timeout=300)
    assert status == 0, err[-3000:]
    lines = (wd / "metrics.jsonl").read_text().splitlines()
    assert lines[:len(before)] == before  # the first run's log up to its checkpoint, kept
    steps = [json.loads(x)["step"] for x in lines]
    assert steps == list(range(1, latest + 3))  # resumed at latest + 1, not from the start
    assert _latest_checkpoint(wd) == latest + 2


# ------------------------------------------------------------------ data
def test_two_processes_write_the_dataset_one_process_writes(tmp_path):
    """`crjax data` split over two processes (each writes every other chunk, process 0
    the manifest) gives the files of one process, byte for byte."""
    from crjax.cli import main

    args = ["--train", "3", "--val", "1", "--test", "2", "--grid", "64", "--walks", "2",
            "--steps", "40", "--scenes-per-chunk", "1", "--no-progress"]
    assert main(["data", str(tmp_path / "one"), *args]) == 0
    port = free_port()
    with Procs() as procs:
        for i in range(2):
            procs.start(crjax("data", str(tmp_path / "two"), *args, "--coordinator",
                              f"localhost:{port}", "--num-processes", "2", "--process-id",
                              str(i)))
        results = procs.wait(timeout=300)
    for status, out, err in results:
        assert status == 0, err[-3000:]
    assert "wrote" in results[0][1] and "wrote" not in results[1][1]  # process 0 reports

    def files(root):
        return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
                if p.is_file()}

    one, two = files(tmp_path / "one"), files(tmp_path / "two")
    assert len(one) == 8 and one.keys() == two.keys()  # 6 chunks, manifest, FORMAT.md
    for k in one:
        assert one[k] == two[k], k
