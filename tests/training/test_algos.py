"""TD3, TQC and RecurrentPPO in train.py; per-rung YAML; the LSTM state in evaluation."""

from __future__ import annotations

import inspect
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("sb3_contrib")
pytest.importorskip("yaml")

import torch  # noqa: E402
import yaml  # noqa: E402

from eelenv.training.algos import ALGOS, algo_class, load_model, load_policy  # noqa: E402
from eelenv.training.config import (  # noqa: E402
    HYPERPARAMS_DIR,
    TrainConfig,
    hyperparams_key,
    load_hyperparams,
    parse_zoo,
)
from eelenv.training.train import CHECKPOINT, load_checkpoint, train  # noqa: E402

OFF_POLICY = """
GardenEelForward-v0:
  n_envs: 4
  n_timesteps: 192
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  learning_starts: 48
  buffer_size: 1000
  batch_size: 32
  gradient_steps: 2
  {noise}
  policy_kwargs: "dict(net_arch=[16, 16])"
"""
LSTM = """
GardenEelForward-v0:
  n_envs: 4
  n_timesteps: 192
  policy: 'MlpLstmPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 16
  batch_size: 32
  n_epochs: 2
  learning_rate: lin_3e-4
  policy_kwargs: "dict(log_std_init=-4.0, lstm_hidden_size=8, net_arch=[16])"
"""
TINY = {"td3": OFF_POLICY.format(noise="noise_type: 'normal'\n  noise_std: 0.05"),
        "tqc": OFF_POLICY.format(noise=""), "recurrentppo": LSTM}


def _base(tmp_path: Path, algo: str) -> dict:
    hp = tmp_path / f"{algo}.yml"
    hp.write_text(TINY[algo])
    return dict(algo=algo, scene="GardenEelForward-v0", hyperparams=str(hp), seed=1,
                eval_freq=0, eval_episodes=2, checkpoint_freq=64, progress=False)


@pytest.mark.parametrize("algo", ["td3", "tqc", "recurrentppo"])
def test_new_algorithms_train_export_and_resume_to_the_same_model(tmp_path, algo):
    """A run killed at a checkpoint and resumed ends where the uninterrupted one does:
    weights, optimiser-free checkpoint arrays (replay buffer, LSTM state) equal."""
    base = _base(tmp_path, algo)
    a = tmp_path / "a"
    summary = train(TrainConfig(out=str(a), keep_checkpoints=True, **base))
    assert summary["steps"] == 192 and summary["config"]["scene"] == "forward"
    assert summary["hyperparams_key"] == "GardenEelForward-v0"
    assert summary["best_on_validation"] is not None  # best/ loaded back and scored
    b = tmp_path / "b"
    b.mkdir()
    shutil.copy(a / "references.json", b / "references.json")
    cfg_b = TrainConfig(out=str(b), **base)
    (b / "config.json").write_text(json.dumps(cfg_b.to_dict()))
    mid = sorted((a / "checkpoints").iterdir())[0]
    assert 0 < load_checkpoint(mid)["step"] < 192
    shutil.copy(mid, b / CHECKPOINT)
    train(cfg_b, resume=True)
    cka, ckb = (load_checkpoint(d / CHECKPOINT) for d in (a, b))
    pa, pb = (load_model(ck["model"], algo).policy.state_dict() for ck in (cka, ckb))
    assert pa.keys() == pb.keys()
    for k, v in pa.items():
        assert torch.equal(v, pb[k]), k
    ra, rb = cka["arrays"], ckb["arrays"]
    assert ra.keys() == rb.keys()
    if algo == "recurrentppo":
        assert "model/_last_lstm_states.pi.0" in ra
    for k in ra:
        if k not in ("vecmonitor/t_start", "model/ep_info_buffer.t"):
            np.testing.assert_array_equal(ra[k], rb[k], err_msg=k)
    # The exported policy (sidecar names the algorithm) acts as the trained model.
    pol = load_policy(a / "final" / "model.zip")
    assert type(pol.model) is algo_class(algo)
    obs = np.random.default_rng(0).normal(size=(3, pol.model.observation_space.shape[0]))
    live = load_model(a / "final" / "model.zip", algo)
    want, _ = live.predict(pol.normalize(obs), deterministic=True)
    got, _ = pol.predict(obs, None, np.ones(3, bool), deterministic=True)
    np.testing.assert_array_equal(got, want)


def test_recurrent_policy_state_is_carried_by_the_scoring():
    """``evaluate`` calls SB3's ``predict(obs, state, episode_start, deterministic)``:
    no state and every episode starting at the first step, then at each step the very
    state the LSTM returned the step before, episodes not restarting; and the state
    changes the actions (so forgetting it would be a different policy)."""
    from eelenv.baselines.scoring import evaluate
    from eelenv.envs.sb3 import GardenEelSB3VecEnv
    from eelenv.tasks import scene_of

    scene = scene_of("forward")
    venv = GardenEelSB3VecEnv(num_envs=2, scene=scene, seed=0)
    torch.manual_seed(0)
    model = algo_class("recurrentppo")(
        "MlpLstmPolicy", venv, device="cpu", n_steps=8, batch_size=16, seed=0,
        policy_kwargs=dict(lstm_hidden_size=8, log_std_init=-4.0))
    venv.close()
    calls = []

    class Recorder:
        def predict(self, obs, state=None, episode_start=None, deterministic=True):
            a, new = model.predict(obs, state, episode_start=episode_start,
                                   deterministic=deterministic)
            calls.append((state, np.array(episode_start), new, obs.copy(), a))
            return a, new

    evaluate(Recorder(), scene, seeds=(11, 12), kicks=0, growth_rate=False)
    assert len(calls) > 2
    state0, start0, *_ = calls[0]
    assert state0 is None and start0.all()
    for prev, cur in zip(calls, calls[1:]):
        assert cur[0] is prev[2] and not cur[1].any()
    # The state matters: step 2's actions with the carried state differ from a reset.
    _, _, _, obs, a = calls[1]
    fresh, _ = model.predict(obs, None, episode_start=np.ones(2, bool), deterministic=True)
    assert not np.allclose(a, fresh)


@pytest.mark.parametrize("algo", ALGOS)
def test_every_yaml_entry_builds_its_model_and_names_its_rung(algo):
    from eelenv.envs.sb3 import GardenEelSB3VecEnv
    from eelenv.tasks import LADDER, SCENES, rung_of

    doc = yaml.safe_load((HYPERPARAMS_DIR / f"{algo}.yml").read_text())
    ids = {r.id for r in LADDER}
    assert set(doc) <= ids, set(doc) - ids
    assert {"GardenEel-v1", "GardenEelForward-v0"} <= set(doc)
    if algo == "recurrentppo":
        assert "GardenEelSparse-v0" in doc
    Algo = algo_class(algo)
    params = set(inspect.signature(Algo.__init__).parameters)
    for key in doc:
        spec = parse_zoo(load_hyperparams(algo, key), algo)
        assert set(spec.kwargs) <= params, (key, set(spec.kwargs) - params)
        scene = rung_of(key).scene
        assert hyperparams_key(algo, scene) == key
        env = GardenEelSB3VecEnv(num_envs=2, seed=0, **SCENES[scene])
        kw = dict(spec.kwargs)
        kw.update({"n_steps": 8, "batch_size": 16} if "n_steps" in kw else
                  {"buffer_size": 100})
        model = Algo(spec.policy, env, device="cpu", **kw)
        assert model.gamma == spec.kwargs["gamma"]
        env.close()


def test_scene_takes_a_ladder_id_and_a_bad_one_is_named(tmp_path, capsys):
    from eelenv.training.train import main

    assert TrainConfig(scene="GardenEelSparse-v0").scene == "sparse"
    assert TrainConfig(scene="GardenEel-v1").scene == "default"
    assert TrainConfig(algo="td3", scene="forward").spec().key == "GardenEelForward-v0"
    # A rung without an entry of its own reads the base entry, and says so.
    assert TrainConfig(algo="td3", scene="gusts").spec().key == "GardenEel-v1"
    with pytest.raises(SystemExit):
        main(["--algo", "td3", "--scene", "GardenEelNope-v0", "--out", str(tmp_path / "x")])
    assert "--scene: scene must be one of" in capsys.readouterr().err
    with pytest.raises(ValueError, match="noise_type"):
        parse_zoo({"noise_type": "ornstein-uhlenbeck"}, "td3")
    with pytest.raises(ValueError, match="noise_std"):
        parse_zoo({"noise_std": -1.0}, "td3")
    with pytest.raises(ValueError, match="MlpLstmPolicy"):
        parse_zoo({"policy": "MlpPolicy"}, "recurrentppo")
    with pytest.raises(ValueError, match="algo must be one of"):
        algo_class("dqn")


@pytest.mark.slow
@pytest.mark.parametrize("algo,zoo", [("td3", "td3"), ("tqc", "tqc"),
                                      ("recurrentppo", "ppo_lstm")])
def test_rl_zoo3_trains_the_new_algorithms_with_our_yaml(tmp_path, algo, zoo):
    """RL Zoo's own train script reads td3/tqc/recurrentppo.yml on a ladder id."""
    import subprocess
    import sys

    pytest.importorskip("rl_zoo3")
    yml = HYPERPARAMS_DIR / f"{algo}.yml"
    env_id = "GardenEelForward-v0"
    hp = ["n_envs:2", "learning_starts:64"] if algo != "recurrentppo" else \
        ["n_envs:2", "n_steps:32", "batch_size:64"]
    out = subprocess.run(
        [sys.executable, "-m", "rl_zoo3.train", "--algo", zoo, "--env", env_id,
         "--gym-packages", "eelenv", "-conf", str(yml), "-n", "256", "--eval-freq", "-1",
         "-f", str(tmp_path), "-params", *hp], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    cfg = next(tmp_path.glob(f"{zoo}/{env_id}_*/{env_id}/config.yml")).read_text()
    assert "net_arch" in cfg and "policy_kwargs" in cfg  # ours, not the Zoo's defaults


def test_references_on_the_sparse_rung_say_the_proprioceptive_law_does_not_apply():
    """train.py's baselines on a rung with angle sensors only: LQR and MPC are scored,
    the proprioceptive entry is NaN with the reason (it used to abort the run)."""
    import math

    from eelenv.tasks import scene_of
    from eelenv.training.callbacks import normalised, run_references

    refs = run_references(scene_of("sparse"), (1_000_000, 1_000_001))
    assert math.isnan(refs["proprioceptive"]["cost_rate"])
    assert "curvature sensors" in refs["proprioceptive"]["note"]
    assert refs["proprioceptive_gain"] is None
    assert refs["passive"]["cost_rate"] > refs["mpc"]["cost_rate"]
    assert normalised(refs["expert"]["cost_rate"], refs) == 1.0
    assert normalised(refs["passive"]["cost_rate"], refs) == 0.0
