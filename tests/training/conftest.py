"""Helpers shared by the training tests, as fixtures (no test module imports another):
process listings and the kill-the-parent check, fake run folders, tiny Minari
datasets and crafted ones."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest


def _processes():
    """(pid, parent pid, command line) of every live process, from /proc (zombies, which
    are dead and only wait to be reaped, left out)."""
    found = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
        except OSError:  # ended meanwhile
            continue
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        if state not in ("Z", "X"):
            found.append((int(d.name), int(ppid), cmd))
    return found


def _kill_parent_leaves_no_child(cmd, marker, children, cwd):
    """Start ``cmd``; once ``children`` processes whose command line holds ``marker``
    run under it, SIGKILL it (no cleanup of its own runs) and wait up to 10 s for every
    process whose command line holds ``marker`` to end. Returns those still left."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while True:
            kids = [p for p, pp, c in _processes() if pp == proc.pid and marker in c]
            if len(kids) >= children:
                break
            assert proc.poll() is None, f"{cmd} ended (exit {proc.returncode}) early"
            assert time.monotonic() < deadline, f"no child of {cmd} came up"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
        deadline = time.monotonic() + 10
        while True:
            left = [(p, c) for p, _, c in _processes() if marker in c]
            if not left or time.monotonic() > deadline:
                return left
            time.sleep(0.05)
    finally:  # whatever the outcome: the orphans are in this process group
        import contextlib

        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)


def _fake_run(root: Path, algo: str, scene: str, seed: int, score: float,
         curve: list[tuple[float, float, float]] = (), *,
         costs: tuple[float, float, list[int]] | None = None,
         episode_costs: list[float] | None = None) -> Path:
    """A run folder as train.py leaves it (the fields aggregate reads); ``costs`` =
    (the final model's cost rate, passive's, the held-out seeds) records them as
    train.py does, ``episode_costs`` the final model's per episode."""
    d = root / algo / scene / f"seed{seed}"
    d.mkdir(parents=True)
    summary = {"config": {"algo": algo, "scene": scene, "seed": seed}, "steps": 1000,
               "train_seconds": 12.5, "final": {"score": score, "survival": 1.0},
               "references": {"passive": {"cost_rate": 10.0}, "expert": {"cost_rate": 1.0}}}
    if costs is not None:
        summary["final"].update(cost_rate=costs[0], episodes=len(costs[2]))
        summary["references"].update(passive={"cost_rate": costs[1]}, seeds=list(costs[2]))
    if episode_costs is not None:
        summary["final"]["episode_costs"] = list(episode_costs)
    (d / "summary.json").write_text(json.dumps(summary))
    if curve:
        rows = ["step,seconds,cost_rate,survival,score,eval_seconds"] + [
            f"{s},{t},1.0,1.0,{v},0.1" for s, t, v in curve]
        (d / "eval.csv").write_text("\n".join(rows) + "\n")
    return d


def _tiny(root, task="weak", policy="expert", seeds=(5, 6), steps=3):
    """A small dataset written as make_dataset writes one (the rung's registered env, its
    spec as the env and the evaluation env), of a few zero-action steps: fast."""
    import gymnasium as gym
    import minari
    import numpy as np
    from minari.data_collector.episode_buffer import EpisodeBuffer

    from eelenv.tasks import rung_of
    from eelenv.training import datasets

    rung = rung_of(task)
    env = gym.make(rung.id)
    buffers = []
    for i, seed in enumerate(seeds):
        obs = [env.reset(seed=seed)[0]]
        acts, rews = [], []
        for _ in range(steps):
            a = np.zeros(env.action_space.shape, np.float32)
            o, r, *_ = env.step(a)
            obs.append(o)
            acts.append(a)
            rews.append(float(r))
        buffers.append(EpisodeBuffer(id=i, seed=seed, observations=obs, actions=acts,
                                     rewards=rews, terminations=[False] * steps,
                                     truncations=[False] * (steps - 1) + [True], infos={}))
    with pytest.MonkeyPatch.context() as m:
        m.setenv("MINARI_DATASETS_PATH", str(root))
        minari.create_dataset_from_buffers(
            dataset_id=datasets.dataset_id(rung.id, policy), buffer=buffers, env=env,
            eval_env=env.spec, algorithm_name=policy, description="tiny",
            author="eelenv", author_email="-", code_permalink="tests")
    env.close()
    return root / datasets.dataset_id(rung.id, policy) / "data" / "metadata.json"


def _craft(meta, *, drop=(), field="env_spec", **spec):
    """Edit ``meta`` (a dataset's data/metadata.json) as an attacker would: drop entries,
    replace fields of its env spec ``field``."""
    m = json.loads(meta.read_text())
    for k in drop:
        del m[k]
    if spec:
        s = json.loads(m[field])
        s.update(spec)
        m[field] = json.dumps(s)
    meta.write_text(json.dumps(m))


def _code(marker):
    """An env spec whose entry point, built, runs a shell command that makes ``marker``."""
    return {"entry_point": "subprocess:getoutput", "kwargs": {"cmd": f"touch {marker}"}}


@pytest.fixture
def processes():
    """``processes()``: (pid, parent pid, command line) of every live process."""
    return _processes


@pytest.fixture
def kill_parent_leaves_no_child():
    """``kill_parent_leaves_no_child(cmd, marker, children, cwd)``: the processes left
    after SIGKILL of ``cmd`` once its children run (empty: they died with it)."""
    return _kill_parent_leaves_no_child


@pytest.fixture
def fake_run():
    """``fake_run(root, algo, scene, seed, score, curve=())``: a run folder as train.py
    leaves it (the fields aggregate reads)."""
    return _fake_run


@pytest.fixture
def tiny_dataset():
    """``tiny_dataset(root, task="weak", policy="expert", seeds=(5, 6), steps=3)``: a
    small Minari dataset of the rung; returns its data/metadata.json."""
    return _tiny


@pytest.fixture
def craft_dataset():
    """``craft_dataset(meta, drop=(), field="env_spec", **spec)``: edit a dataset's
    metadata as an attacker would."""
    return _craft


@pytest.fixture
def code_spec():
    """``code_spec(marker)``: an env spec whose entry point, built, makes ``marker``."""
    return _code
