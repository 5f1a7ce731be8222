"""Training pipeline: YAML in RL Zoo format, exact resume, determinism, the shipped policy."""

from __future__ import annotations

import inspect
import json
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
pytest.importorskip("yaml")

import torch  # noqa: E402
from eelenv.training.config import (  # noqa: E402
    ENV_ID,
    HYPERPARAMS_DIR,
    TrainConfig,
    load_hyperparams,
    parse_zoo,
)
from eelenv.training.train import CHECKPOINT, env_state, load_checkpoint, train  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

# A tiny PPO: 4 copies × 16 steps = 64 env steps per iteration.
TINY = """
GardenEel-v0:
  n_envs: 4
  n_timesteps: 256
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  n_steps: 16
  batch_size: 32
  n_epochs: 2
  learning_rate: lin_3e-4
  gamma: 0.99
  policy_kwargs: "dict(log_std_init=-4.0, activation_fn=nn.Tanh, net_arch=[16, 16])"
"""


# -- hyperparameters ----------------------------------------------------------------
@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_shipped_yaml_parses_into_valid_sb3_kwargs(algo):
    from stable_baselines3 import PPO, SAC

    from eelenv.envs.sb3 import GardenEelSB3VecEnv

    Algo = {"ppo": PPO, "sac": SAC}[algo]
    raw = load_hyperparams(algo)
    assert set(raw) >= {"n_envs", "n_timesteps", "policy"}
    spec = parse_zoo(raw, algo)
    params = set(inspect.signature(Algo.__init__).parameters)
    assert set(spec.kwargs) <= params, set(spec.kwargs) - params
    assert spec.n_envs >= 1 and spec.n_timesteps >= 1
    assert isinstance(spec.kwargs["gamma"], float)
    lr = spec.kwargs["learning_rate"]  # a number or a Zoo schedule, not YAML's "3e-4"
    assert isinstance(lr if isinstance(lr, float) else lr(1.0), float)
    # The kwargs build a model on the batched env, as the Zoo would.
    env = GardenEelSB3VecEnv(num_envs=2, seed=0)
    kw = dict(spec.kwargs)
    if algo == "ppo":
        kw.update(n_steps=8, batch_size=16)
    else:
        kw.update(buffer_size=100)
    model = Algo(spec.policy, env, device="cpu", **kw)
    assert model.policy is not None
    env.close()


def test_hyperparams_train_on_the_gym_make_path_as_rl_zoo_does():
    """RL Zoo builds ``make_vec_env(env_id)`` of single envs, then VecNormalize."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    from eelenv.envs.registration import register_envs

    register_envs()
    spec = parse_zoo(load_hyperparams("ppo"), "ppo")
    env = VecNormalize(make_vec_env(ENV_ID, n_envs=2, seed=0), **spec.normalize)
    kw = {**spec.kwargs, "n_steps": 16, "batch_size": 32, "n_epochs": 1}
    model = PPO(spec.policy, env, device="cpu", seed=0, **kw).learn(32)
    assert model.num_timesteps == 32
    env.close()


def test_zoo_preprocessing(tmp_path):
    import torch.nn as nn

    p = tmp_path / "h.yml"
    p.write_text(TINY)
    spec = parse_zoo(load_hyperparams("ppo", path=p))
    assert spec.normalize == {"norm_obs": True, "norm_reward": True, "gamma": 0.99}
    assert spec.kwargs["policy_kwargs"]["activation_fn"] is nn.Tanh
    lr = spec.kwargs["learning_rate"]
    assert lr(1.0) == pytest.approx(3e-4) and lr(0.5) == pytest.approx(1.5e-4)
    with pytest.raises(ValueError, match="gamma"):
        parse_zoo({"gamma": "0.99"})
    with pytest.raises(ValueError, match="n_envs"):
        parse_zoo({"n_envs": 0})
    with pytest.raises(ValueError, match="env_wrapper"):
        parse_zoo({"env_wrapper": "x"})
    with pytest.raises(ValueError, match="no entry"):
        load_hyperparams("ppo", env_id="Other-v0")
    assert ENV_ID in (HYPERPARAMS_DIR / "ppo.yml").read_text()


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="algo"):
        TrainConfig(algo="dqn")
    with pytest.raises(ValueError, match="timesteps"):
        TrainConfig(timesteps=0)
    with pytest.raises(ValueError, match="eval_episodes"):
        TrainConfig(eval_episodes=1)
    with pytest.raises(ValueError, match="unknown config"):
        TrainConfig.from_dict({"lr": 1.0})


# -- runs -------------------------------------------------------------------------------
def _cfg(tmp_path: Path, name: str, **kw) -> TrainConfig:
    hp = tmp_path / "tiny.yml"
    if not hp.exists():
        hp.write_text(TINY)
    base = dict(out=str(tmp_path / name), hyperparams=str(hp), seed=3, eval_freq=128,
                eval_episodes=4, checkpoint_freq=64, progress=False)
    return TrainConfig(**{**base, **kw})


def _share_references(src: Path, dst: Path) -> None:
    """The baselines' costs depend only on scene and seeds: compute them once."""
    dst.mkdir(parents=True, exist_ok=True)
    shutil.copy(src / "references.json", dst / "references.json")


def _final_state(out: Path) -> dict:
    from eelenv.policies import load_model

    ck = load_checkpoint(out / CHECKPOINT)
    model = load_model(ck["model"], "ppo")
    return {"step": ck["step"], "params": model.policy.state_dict(),
            "optim": model.policy.optimizer.state_dict(), "env": ck["arrays"],
            "eval": ck["state"]["callbacks"]["eval"]["history"],
            "rng": ck["state"]["rng"]}


def _assert_same(a: dict, b: dict) -> None:
    assert a["step"] == b["step"]
    for k, v in a["params"].items():
        assert torch.equal(v, b["params"][k]), k
    sa, sb = a["optim"]["state"], b["optim"]["state"]
    assert sa.keys() == sb.keys()
    for i in sa:
        for k in ("exp_avg", "exp_avg_sq"):
            assert torch.equal(sa[i][k], sb[i][k]), (i, k)
    # Every array of the checkpoint: env state, wrappers, rollout state (the wall
    # clock of VecMonitor and of the episode infos excepted).
    assert a["env"].keys() == b["env"].keys()
    for k, v in a["env"].items():
        if k not in ("vecmonitor/t_start", "model/ep_info_buffer.t"):
            np.testing.assert_array_equal(v, b["env"][k], err_msg=k)
    assert a["rng"] == b["rng"]
    assert [(r["step"], r["cost_rate"]) for r in a["eval"]] == \
        [(r["step"], r["cost_rate"]) for r in b["eval"]]


@pytest.fixture(scope="module")
def reference_run(tmp_path_factory):
    """An uninterrupted tiny run keeping every checkpoint."""
    tmp = tmp_path_factory.mktemp("train")
    cfg = _cfg(tmp, "a", keep_checkpoints=True)
    summary = train(cfg)
    return tmp, cfg, summary


def test_run_writes_logs_checkpoint_and_final_model(reference_run):
    tmp, cfg, summary = reference_run
    out = Path(cfg.out)
    for f in ("config.json", CHECKPOINT, "progress.csv", "eval.csv", "references.json",
              "summary.json", "final/model.zip", "final/model.vecnormalize.npz"):
        assert (out / f).exists(), f
    assert summary["steps"] == 256
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == [
        f"step_{s:010d}.npz" for s in (64, 128, 192, 256)]
    rows = (out / "progress.csv").read_text().splitlines()
    assert len(rows) == 1 + 4  # header + one row per iteration
    ev = (out / "eval.csv").read_text().splitlines()
    assert ev[0].startswith("step,seconds,cost_rate,survival,score")
    assert [float(r.split(",")[0]) for r in ev[1:]] == [128.0, 256.0]
    refs = summary["references"]
    assert refs["passive"]["cost_rate"] > refs["mpc"]["cost_rate"]
    assert np.isfinite(summary["final"]["score"])


def test_resume_from_a_checkpoint_equals_the_uninterrupted_run(reference_run):
    tmp, cfg, _ = reference_run
    a = Path(cfg.out)
    b = tmp / "b"
    _share_references(a, b)
    cfg_b = TrainConfig.from_dict({**cfg.to_dict(), "out": str(b), "keep_checkpoints": False})
    (b / "config.json").write_text(json.dumps(cfg_b.to_dict()))
    shutil.copy(a / "checkpoints" / f"step_{128:010d}.npz", b / CHECKPOINT)
    # The killed process had also logged one row past its checkpoint.
    rows = (a / "progress.csv").read_text().splitlines()
    (b / "progress.csv").write_text("\n".join(rows[:4]) + "\n")
    train(cfg_b, resume=True)
    _assert_same(_final_state(a), _final_state(b))
    rows_b = (b / "progress.csv").read_text().splitlines()
    col = rows[0].split(",").index("time/total_timesteps")
    assert [r.split(",")[col] for r in rows_b[1:]] == ["64", "128", "192", "256"]


def test_same_seed_same_run_other_seed_differs(reference_run):
    tmp, cfg, _ = reference_run
    c = tmp / "c"
    _share_references(Path(cfg.out), c)
    train(TrainConfig.from_dict({**cfg.to_dict(), "out": str(c), "keep_checkpoints": False}))
    _assert_same(_final_state(Path(cfg.out)), _final_state(c))
    d = tmp / "d"
    _share_references(Path(cfg.out), d)
    train(TrainConfig.from_dict({**cfg.to_dict(), "out": str(d), "seed": 4,
                                 "keep_checkpoints": False}))
    pa, pd = _final_state(Path(cfg.out))["params"], _final_state(d)["params"]
    assert any(not torch.equal(v, pd[k]) for k, v in pa.items())


def test_existing_run_needs_resume_and_resume_needs_the_same_config(reference_run):
    tmp, cfg, _ = reference_run
    with pytest.raises(ValueError, match="--resume"):
        train(cfg)
    with pytest.raises(ValueError, match="seed"):
        train(TrainConfig.from_dict({**cfg.to_dict(), "seed": 99}), resume=True)
    with pytest.raises(ValueError, match="no checkpoint"):
        train(TrainConfig.from_dict({**cfg.to_dict(), "out": str(tmp / "none")}), resume=True)


def test_exported_policy_applies_the_saved_normalisation(reference_run):
    from eelenv.baselines.scoring import as_policy
    from stable_baselines3 import PPO

    from eelenv.policies import load_policy

    _, cfg, _ = reference_run
    path = Path(cfg.out) / "final" / "model.zip"
    pol = load_policy(path)
    ck = load_checkpoint(Path(cfg.out) / CHECKPOINT)
    vn = env_state_normalizer(ck)
    obs = np.random.default_rng(0).normal(size=(5, pol.model.observation_space.shape[0]))
    obs = obs.astype(np.float32)
    model = PPO.load(path, device="cpu")
    z = np.clip((obs - vn.mean) / np.sqrt(vn.var + 1e-8), -10, 10).astype(np.float32)
    want, _ = model.predict(z, deterministic=True)
    got, _ = pol.predict(obs)
    np.testing.assert_array_equal(got, want)
    assert not np.allclose(pol.normalize(obs), obs)
    got1, _ = as_policy(str(path)).predict(obs[0])  # the baselines harness path
    # One observation goes through a matrix-vector product, not a batch: rounding only.
    np.testing.assert_allclose(got1, want[0], rtol=1e-5, atol=1e-8)


def env_state_normalizer(ck: dict):
    """The VecNormalize observation statistics stored in a checkpoint."""
    from types import SimpleNamespace

    a = ck["arrays"]
    return SimpleNamespace(mean=a["vecnormalize/obs_rms.mean"], var=a["vecnormalize/obs_rms.var"])


def test_env_state_covers_the_batched_env():
    from eelenv.envs.sb3 import GardenEelSB3VecEnv
    from eelenv.envs.state import VECTOR_STATE_FIELDS

    env = GardenEelSB3VecEnv(num_envs=2, seed=0)
    env.reset()
    state = env_state(env)
    assert {k[4:] for k in state if k.startswith("env/")} == {*VECTOR_STATE_FIELDS, "version"}
    # Every mutable array the env has is in the state (constants are rebuilt).
    inner = env.venv
    rebuilt = {"_ones", "_M_state", "_M_read"}
    arrays = {k for k, v in vars(inner).items() if isinstance(v, np.ndarray)} - rebuilt
    assert arrays <= set(VECTOR_STATE_FIELDS.values())
    env.close()


def test_an_env_state_of_another_layout_is_refused():
    from eelenv.training.train import set_env_state

    from eelenv.envs.sb3 import GardenEelSB3VecEnv
    from eelenv.envs.state import EnvState

    a = GardenEelSB3VecEnv(num_envs=2, seed=0)
    a.reset()
    state = env_state(a)
    with pytest.raises(ValueError, match="does not fit"):
        set_env_state(GardenEelSB3VecEnv(num_envs=3, seed=0), state)
    b = GardenEelSB3VecEnv(num_envs=2, seed=1)
    b.reset()
    before = env_state(b)
    bad_cases = {
        "Y": {**state, "env/Y": state["env/Y"][0]},  # one buffer, as before version 2
        "Y'": {**state, "env/Y": state["env/Y"].astype(np.float32)},
        "version": {**state, "env/version": np.array(99)},
        "missing": {k: v for k, v in state.items() if k != "env/xi"},
        "np_random": {**state, "env/np_random": np.array('{"bit_generator": "os"}')},
        "cur": {**state, "env/cur": np.array(2)},
    }
    for name, bad in bad_cases.items():
        with pytest.raises(ValueError, match=name.rstrip("'") if name != "missing" else "xi"):
            set_env_state(b, bad)
        after = env_state(b)
        for k, v in before.items():  # nothing was set
            if k != "vecmonitor/t_start":
                np.testing.assert_array_equal(after[k], v, err_msg=(name, k))
    st = b.venv.get_state()
    assert isinstance(st, EnvState) and st.version == 1
    with pytest.raises(ValueError, match="read-only"):
        st.arrays["Y"][0, 0, 0] = 1.0
    with pytest.raises(TypeError):
        st.arrays["Y"] = None  # a frozen mapping


def test_a_restored_env_state_continues_exactly():
    """Checkpointed mid-run (episodes ending at different steps, the rings of starts
    part used), restored into a fresh env: the same steps as the original."""
    from eelenv.training.train import set_env_state

    from eelenv.envs.sb3 import GardenEelSB3VecEnv

    rng = np.random.default_rng(0)
    acts = rng.uniform(-0.05, 0.05, (120, 6, 4)).astype(np.float32)
    a = GardenEelSB3VecEnv(num_envs=6, seed=3)
    a.reset()
    for act in acts[:60]:
        a.step(act)
    state = env_state(a)
    b = GardenEelSB3VecEnv(num_envs=6, seed=99)
    b.reset()
    b.step(acts[0])
    set_env_state(b, state)
    dones = 0
    for act in acts[60:]:
        oa, ra, da, _ = a.step(act)
        ob, rb, db, _ = b.step(act)
        np.testing.assert_array_equal(ob, oa)
        np.testing.assert_array_equal(rb, ra)
        dones += int(da.sum())
    assert dones > 6


TINY_SAC = """
GardenEel-v0:
  n_envs: 4
  n_timesteps: 192
  policy: 'MlpPolicy'
  normalize: "dict(norm_obs=True, norm_reward=True)"
  learning_rate: !!float 3e-4
  buffer_size: 1000
  batch_size: 32
  learning_starts: 64
  gamma: 0.99
  train_freq: 4
  gradient_steps: 2
  ent_coef: 'auto'
  policy_kwargs: "dict(log_std_init=-4.0, net_arch=[16, 16])"
"""


def test_sac_resume_restores_the_replay_buffer(tmp_path):
    from eelenv.policies import load_model

    hp = tmp_path / "sac.yml"
    hp.write_text(TINY_SAC)
    base = dict(algo="sac", hyperparams=str(hp), seed=1, eval_freq=0, eval_episodes=2,
                checkpoint_freq=96, keep_checkpoints=True, progress=False)
    a = tmp_path / "a"
    train(TrainConfig(out=str(a), **base))
    b = tmp_path / "b"
    _share_references(a, b)
    cfg_b = TrainConfig(out=str(b), **{**base, "keep_checkpoints": False})
    (b / "config.json").write_text(json.dumps(cfg_b.to_dict()))
    mid = sorted((a / "checkpoints").iterdir())[0]
    assert load_checkpoint(mid)["step"] < 192
    shutil.copy(mid, b / CHECKPOINT)
    train(cfg_b, resume=True)
    pa, pb = (load_model(load_checkpoint(d / CHECKPOINT)["model"], "sac").policy.state_dict()
              for d in (a, b))
    for k, v in pa.items():
        assert torch.equal(v, pb[k]), k
    ra, rb = (load_checkpoint(d / CHECKPOINT)["arrays"] for d in (a, b))
    assert ra["replay/observations"].shape[0] == 1000 // 4
    for k in ra:
        if k.startswith("replay/"):
            np.testing.assert_array_equal(ra[k], rb[k], err_msg=k)


@pytest.mark.slow
def test_killed_run_resumes_to_the_same_model(tmp_path):
    """SIGKILL a real run after its first checkpoint; --resume reaches the same model."""
    hp = tmp_path / "tiny.yml"
    hp.write_text(TINY.replace("n_timesteps: 256", "n_timesteps: 1280"))
    args = ["--hyperparams", str(hp), "--seed", "5", "--eval-freq", "640",
            "--eval-episodes", "4", "--checkpoint-freq", "64", "--no-progress"]
    cmd = [sys.executable, "-m", "training.train"]
    subprocess.run(cmd + args + ["--out", str(tmp_path / "full")], check=True, cwd=ROOT)
    killed = tmp_path / "killed"
    proc = subprocess.Popen(cmd + args + ["--out", str(killed)], cwd=ROOT)
    deadline = time.monotonic() + 600
    while not (killed / CHECKPOINT).exists() and proc.poll() is None \
            and time.monotonic() < deadline:
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert load_checkpoint(killed / CHECKPOINT)["step"] < 1280  # killed mid-run
    subprocess.run(cmd + ["--out", str(killed), "--resume", "--no-progress"], check=True,
                   cwd=ROOT)
    _assert_same(_final_state(tmp_path / "full"), _final_state(killed))


# -- the shipped policy ---------------------------------------------------------------
def test_shipped_policy_beats_the_proprioceptive_law_on_held_out_seeds():
    from eelenv.baselines.compare import GAINS
    from eelenv.baselines.controllers import Proprioceptive
    from eelenv.baselines.scoring import DEFAULT_SEEDS, TRAIN_SEEDS, evaluate, tune

    from eelenv.dynamics.task import build_task
    from eelenv.policies import load_policy, shipped_policy_path
    from eelenv.scene import Scene

    path = shipped_policy_path()
    assert path.exists(), path
    assert path.stat().st_size < 1_000_000
    assert (path.parent / "ppo_default.command.txt").exists()
    assert shipped_policy_path("forward").exists()
    assert not shipped_policy_path("no-such-scene").exists()
    scene = Scene()
    task = build_task(scene)
    g, _ = tune(lambda v: Proprioceptive(task, gain=v), GAINS, scene, seeds=TRAIN_SEEDS)
    prop = evaluate(Proprioceptive(task, gain=g), scene, seeds=DEFAULT_SEEDS, kicks=0)
    ppo = evaluate(load_policy(path), scene, seeds=DEFAULT_SEEDS, kicks=0)
    assert ppo.cost_rate < prop.cost_rate, (ppo.cost_rate, prop.cost_rate)
    # The default base posture is linearly unstable: PPO must keep it.
    assert ppo.survival > prop.survival
    assert ppo.survival >= 0.5, ppo.survival


@pytest.mark.slow
def test_rl_zoo3_trains_with_the_shipped_yaml(tmp_path):
    """RL Zoo's own train script, our YAML (runs only where rl_zoo3 is installed)."""
    pytest.importorskip("rl_zoo3")
    yml = Path(__file__).resolve().parents[1] / "training" / "hyperparams" / "ppo.yml"
    out = subprocess.run(
        [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "GardenEel-v0",
         "--gym-packages", "eelenv", "-conf", str(yml), "-n", "2048", "--eval-freq", "-1",
         "-f", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    cfg = next(tmp_path.glob("ppo/GardenEel-v0_*/GardenEel-v0/config.yml")).read_text()
    assert "log_std_init" in cfg  # our hyperparameters, not the Zoo's defaults
