"""Shipping a policy writes only into --data, with names it knows, and all or nothing.

(The end-to-end ship of a trained run, its choice and stock SB3 loading, is in
test_training.py; here the runs are small untrained policies and the scores are stubs,
since what is tested is which files change.)"""

from __future__ import annotations

import json
import os
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from eelenv.training import ship  # noqa: E402


def _run(root: Path, *, algo: str = "ppo", scene: str = "default", val: float = 1.0,
         seed: int = 0, summary: dict | None = None) -> Path:
    """A finished train.py run folder (the files ship reads) whose best/ model is a small
    untrained PPO with observation statistics; ``algo`` and ``scene`` as recorded."""
    import gymnasium as gym
    from stable_baselines3 import PPO

    from eelenv.envs import register_envs
    from eelenv.policies import export_policy

    register_envs()
    env = gym.make("GardenEel-v1")
    d = env.observation_space.shape[0]
    model = PPO("MlpPolicy", env, policy_kwargs={"net_arch": {"pi": [8], "vf": [8]}},
                seed=seed, device="cpu")
    rng = np.random.default_rng(seed)
    rms = SimpleNamespace(mean=rng.normal(0, 0.1, d), var=rng.uniform(0.5, 2.0, d))
    (root / "best").mkdir(parents=True)
    export_policy(model, rms, root / "best" / "model.zip", "ppo")
    env.close()
    (root / "best" / "step.json").write_text(json.dumps({"step": 128}))
    (root / "config.json").write_text(json.dumps({"algo": algo, "scene": scene,
                                                  "seed": seed, "scene_kwargs": {}}))
    (root / "eval.csv").write_text(f"step,score,best_val_cost_rate\n128,0.5,{val!r}\n")
    (root / "summary.json").write_text(json.dumps(
        summary if summary is not None else {"steps": 256, "train_seconds": 3.0}))
    return root


@pytest.fixture
def quick(monkeypatch):
    """The held-out scores and the clip count stubbed (the files are what is tested)."""
    from eelenv.baselines import scoring

    def evaluate(*a, **k):
        return SimpleNamespace(score=0.5, score_ci=(0.4, 0.6), survival=1.0, cost_rate=1.0,
                               status="ok", note="")

    monkeypatch.setattr(scoring, "evaluate", evaluate)
    monkeypatch.setattr(ship, "clip_binding", lambda *a, **k: (0, 1))


def _shipped(data: Path) -> None:
    """A data folder with the PPO policy shipped for 'default' and a SAC one beside it."""
    data.mkdir()
    for name in ("ppo_default.zip", "ppo_default.sidecar.npz",
                 "ppo_default.command.txt", "sac_default.zip",
                 "sac_default.sidecar.npz", "sac_default.command.txt"):
        (data / name).write_bytes(f"the shipped {name}".encode())


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file()}


@pytest.mark.parametrize("config, field", [
    ({"algo": "../../escaped"}, "algo"),
    ({"algo": "/tmp/escaped"}, "algo"),
    ({"algo": "PPO"}, "algo"),
    ({"scene": "../../escaped"}, "scene"),
    ({"scene": "GardenEel-v1"}, "scene"),
])
def test_names_from_config_json_never_leave_data(tmp_path, quick, capsys, config, field):
    """issue 25.3: ``algo`` "../../escaped" in config.json made ship create folders and
    stage the zip outside --data, then delete the policy it had just shipped and report
    success. Now refused, naming the file and the field, and nothing changes."""
    run = _run(tmp_path / "work" / "runs" / "r", **config)
    data = tmp_path / "work" / "data"
    _shipped(data)
    before = _tree(tmp_path)
    with pytest.raises(SystemExit) as e:
        ship.main([str(run), "--data", str(data), "--no-incumbent"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert f"{run / 'config.json'}: {field} {config[field]!r} is not a known" in err
    assert _tree(tmp_path) == before


def test_a_ship_writes_the_policy_and_removes_the_other_algorithms(tmp_path, quick):
    run = _run(tmp_path / "r")
    data = tmp_path / "data"
    _shipped(data)
    assert ship.main([str(run), "--data", str(data), "--no-incumbent"]) == 0
    got = _tree(data)
    assert sorted(got) == ["ppo_default.command.txt", "ppo_default.sidecar.npz",
                           "ppo_default.zip"]
    from eelenv.policies import load_policy

    assert load_policy(data / "ppo_default.zip").mean is None  # folded
    assert "folded (this file)" in got["ppo_default.command.txt"].decode()


def test_a_ship_that_fails_midway_leaves_the_shipped_files_as_they_were(tmp_path, quick,
                                                                        monkeypatch):
    """The policy's zip is moved in, then moving its sidecar fails: the zip, its
    sidecar, its command and the other algorithm's files are the bytes they were."""
    run = _run(tmp_path / "r")
    data = tmp_path / "data"
    _shipped(data)
    before = _tree(data)
    real = os.replace
    failed = []

    def replace(src, dst, *a, **k):
        if Path(dst) == data / "ppo_default.sidecar.npz" and not failed:
            failed.append(dst)
            raise OSError(28, "No space left on device")
        return real(src, dst, *a, **k)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(OSError, match="No space left"):
        ship.main([str(run), "--data", str(data), "--no-incumbent"])
    assert failed and _tree(data) == before
    assert not [p for p in data.iterdir() if p.name.startswith(".ship-")]
    # the same ship, nothing failing, then writes (the failure was the only obstacle)
    assert ship.main([str(run), "--data", str(data), "--no-incumbent"]) == 0
    assert _tree(data)["ppo_default.zip"] != before["ppo_default.zip"]


def test_a_bad_summary_is_refused_before_any_shipped_file_changes(tmp_path, quick, capsys):
    """summary.json's train_seconds null: today's ship replaced the policy and removed the
    other algorithm's, then failed formatting the command file (a TypeError)."""
    run = _run(tmp_path / "r", summary={"steps": 256, "train_seconds": None})
    data = tmp_path / "data"
    _shipped(data)
    before = _tree(data)
    with pytest.raises(SystemExit) as e:
        ship.main([str(run), "--data", str(data), "--no-incumbent"])
    assert e.value.code == 2
    assert f"{run / 'summary.json'}: train_seconds None" in capsys.readouterr().err
    assert _tree(data) == before
