"""The resumable plan runner: skip finished runs, resume checkpointed ones, aggregate."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

from eelenv.training.ladder_runs import main, plan, run_dir, status  # noqa: E402
from eelenv.training.train import CHECKPOINT  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TINY = """
GardenEelForward-v0:
  n_envs: 4
  n_timesteps: 256
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 16
  batch_size: 32
  n_epochs: 2
  learning_rate: lin_3e-4
  policy_kwargs: "dict(log_std_init=-4.0, net_arch=[16, 16])"
"""


def test_plan_and_status_decide_what_runs(tmp_path, capsys):
    todo = plan(["ppo", "td3"], ["forward", "GardenEel-v1"], [0, 1])
    assert len(todo) == 8 and todo[0] == ("ppo", "GardenEelForward-v0", 0)
    done = run_dir(tmp_path, "ppo", "GardenEelForward-v0", 0)
    done.mkdir(parents=True)
    (done / "summary.json").write_text(json.dumps({"steps": 1000}))
    half = run_dir(tmp_path, "ppo", "GardenEelForward-v0", 1)
    half.mkdir(parents=True)
    (half / CHECKPOINT).write_bytes(b"x")
    assert status(done, 1000) == "done" and status(done, None) == "done"
    assert status(done, 2000) == "new"  # a larger budget extends it (no checkpoint here)
    assert status(half, 1000) == "resume"
    assert status(tmp_path / "nothing", 1000) == "new"
    assert main(["--algos", "ppo", "--rungs", "forward", "--seeds", "0", "1", "2",
                 "--timesteps", "1000", "--out", str(tmp_path), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "seed 0: finished, skipped" in out and "seed 1: resuming" in out
    assert "seed 2: starting" in out and out.count("--resume") == 1
    assert "1 already finished, 1 resumed, 1 started, 0 failed" in out
    for args, msg in ((["--algos", "dqn"], "--algos: 'dqn'"),
                      (["--algos", "ppo", "--rungs", "nope"], "--rungs: no ladder rung"),
                      (["--algos", "ppo", "ppo"], "--algos: give each value once")):
        argv = [*args, "--out", str(tmp_path), "--dry-run"]
        if "--rungs" not in args:
            argv += ["--rungs", "forward"]
        with pytest.raises(SystemExit):
            main(argv)
        assert msg in capsys.readouterr().err


def test_archive_keeps_each_finished_run_s_record(tmp_path, capsys, fake_run):
    pytest.importorskip("rliable")
    out, arch = tmp_path / "runs", tmp_path / "arch"
    for seed in (0, 1):
        fake_run(out, "ppo", "GardenEelForward-v0", seed, 0.5 + seed / 10, [(100, 1.0, 0.5)])
    argv = ["--algos", "ppo", "--rungs", "forward", "--seeds", "0", "1", "--timesteps",
            "1000", "--out", str(out), "--archive", str(arch), "--no-aggregate"]
    assert main(argv) == 0
    assert "seed 1: archived into" in capsys.readouterr().out
    rec = arch / "ppo" / "GardenEelForward-v0" / "seed1"
    assert (rec / "summary.json").read_bytes() == \
        (out / "ppo" / "GardenEelForward-v0" / "seed1" / "summary.json").read_bytes()
    assert main(argv) == 0 and "archived" not in capsys.readouterr().out  # already there
    # A rerun that differs from the archived record is not written over: reported, exit 1.
    (out / "ppo" / "GardenEelForward-v0" / "seed0" / "eval.csv").write_text(
        "step,seconds,score\n100,1.0,0.9\n")
    assert main(argv) == 1
    got = capsys.readouterr().out
    assert "seed 0: NOT ARCHIVED" in got and "pass --replace" in got and "1 failed" in got


@pytest.mark.slow
def test_a_killed_plan_resumes_and_aggregates(tmp_path):
    """SIGKILL the plan during its first run (after a checkpoint); the re-run resumes
    that run, starts the other, skips nothing twice and aggregates both."""
    hp = tmp_path / "hp"
    hp.mkdir()
    (hp / "ppo.yml").write_text(TINY.replace("n_timesteps: 256", "n_timesteps: 640"))
    out = tmp_path / "plan"
    cmd = [sys.executable, "-m", "eelenv.training.ladder_runs", "--algos", "ppo",
           "--rungs", "forward", "--seeds", "0", "1", "--eval-freq", "128",
           "--eval-episodes", "2", "--checkpoint-freq", "64", "--hyperparams-dir", str(hp),
           "--out", str(out)]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, cwd=ROOT, env=env, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    first = run_dir(out, "ppo", "GardenEelForward-v0", 0)
    deadline = time.monotonic() + 300
    while not (first / CHECKPOINT).exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)  # the plan and its train.py child
    proc.wait()
    assert status(first, 640) == "resume"
    again = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                           timeout=600)
    assert again.returncode == 0, again.stdout[-2000:] + again.stderr[-2000:]
    assert "0 already finished, 1 resumed, 1 started, 0 failed" in again.stdout
    for seed in (0, 1):
        s = json.loads((run_dir(out, "ppo", "GardenEelForward-v0", seed) /
                        "summary.json").read_text())
        assert s["steps"] == 640
    res = json.loads((out / "aggregate" / "aggregate.json").read_text())
    assert [(g["algo"], g["n_runs"]) for g in res["groups"]] == [("ppo", 2)]
    third = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                           timeout=600)
    assert "2 already finished, 0 resumed, 0 started" in third.stdout


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")
def test_a_killed_plan_leaves_no_training_process(tmp_path, kill_parent_leaves_no_child):
    """kill -9 of the plan takes its train.py child with it (before: the child ran on
    under PID 1 and its lock refused the next run of the plan)."""
    hp = tmp_path / "hp"
    hp.mkdir()
    (hp / "ppo.yml").write_text(TINY)
    out = tmp_path / "plan"
    cmd = [sys.executable, "-m", "eelenv.training.ladder_runs", "--algos", "ppo",
           "--rungs", "forward", "--seeds", "0", "--timesteps", "1e7",
           "--hyperparams-dir", str(hp), "--out", str(out)]
    assert kill_parent_leaves_no_child(cmd, str(out / "ppo"), 1, ROOT) == []


@pytest.mark.slow
def test_a_plan_on_a_dask_cluster_survives_a_killed_worker(tmp_path, processes):
    """--scheduler: each run is a task on the cluster (two workers, two runs at once).
    SIGKILL the worker that runs seed 0 after its first checkpoint: its train process
    dies with it, the scheduler gives the task to a worker again, and the run resumes
    from the checkpoint; the plan ends with both runs finished."""
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    hp = tmp_path / "hp"
    hp.mkdir()
    (hp / "ppo.yml").write_text(TINY.replace("n_timesteps: 256", "n_timesteps: 640"))
    out = tmp_path / "plan"
    first = run_dir(out, "ppo", "GardenEelForward-v0", 0)
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        cmd = [sys.executable, "-m", "eelenv.training.ladder_runs", "--algos", "ppo",
               "--rungs", "forward", "--seeds", "0", "1", "--eval-freq", "128",
               "--eval-episodes", "2", "--checkpoint-freq", "64", "--hyperparams-dir",
               str(hp), "--out", str(out), "--no-aggregate",
               "--scheduler", cluster.scheduler_address]
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, start_new_session=True,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            deadline = time.monotonic() + 300
            while not (first / CHECKPOINT).exists() and time.monotonic() < deadline:
                time.sleep(0.05)
            assert (first / CHECKPOINT).exists(), "no checkpoint of seed 0 in 300 s"
            (train_pid, worker_pid), = [(pid, ppid) for pid, ppid, c in processes()
                                        if "eelenv.training.train" in c and str(first) in c]
            os.kill(worker_pid, signal.SIGKILL)
            text, _ = proc.communicate(timeout=900)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, text[-3000:]
    assert "2 started, 0 failed" in text
    for seed in (0, 1):
        assert status(run_dir(out, "ppo", "GardenEelForward-v0", seed), 640) == "done"
    alive = {pid for pid, _, _ in processes()}
    assert train_pid not in alive and worker_pid not in alive
