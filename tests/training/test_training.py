"""Training pipeline: YAML in RL Zoo format, exact resume, determinism, the shipped policy."""

from __future__ import annotations

import inspect
import json
import math
import re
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

ROOT = Path(__file__).resolve().parents[2]

# A tiny PPO: 4 copies × 16 steps = 64 env steps per iteration.
TINY = """
GardenEel-v1:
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
    # The YAML's values reach the model (not SB3's defaults).
    assert model.gamma == spec.kwargs["gamma"] and model.n_envs == 2
    assert model.learning_rate == spec.kwargs["learning_rate"]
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
    # a learned entropy coefficient, as SB3 reads it: SAC's and TQC's only
    assert parse_zoo({"ent_coef": "auto_0.1"}, "sac").kwargs["ent_coef"] == "auto_0.1"
    assert parse_zoo({"ent_coef": "auto"}, "tqc").kwargs["ent_coef"] == "auto"
    with pytest.raises(ValueError, match="ent_coef 'auto': a learned entropy .* ppo takes"):
        parse_zoo({"ent_coef": "auto"}, "ppo")
    for bad in ("auto_0", "auto_x", "auto_nan", "auto_"):
        with pytest.raises(ValueError, match="ent_coef must be a number >= 0, 'auto' or"):
            parse_zoo({"ent_coef": bad}, "sac")
    with pytest.raises(ValueError, match="no entry"):
        load_hyperparams("ppo", env_id="Other-v0")
    assert ENV_ID in (HYPERPARAMS_DIR / "ppo.yml").read_text()


def test_config_validation_names_the_field():
    with pytest.raises(ValueError, match="algo"):
        TrainConfig(algo="dqn")
    with pytest.raises(ValueError, match="timesteps"):
        TrainConfig(timesteps=0)
    from eelenv.training.config import MAX_TIMESTEPS

    for bad in (MAX_TIMESTEPS + 1, 1.5, True):
        with pytest.raises(ValueError, match="timesteps"):
            TrainConfig(timesteps=bad)
    assert TrainConfig(timesteps=5e6).timesteps == 5_000_000  # a whole real, as an int
    with pytest.raises(ValueError, match="n_timesteps must be at most"):
        parse_zoo({"n_timesteps": 1e30})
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
              "summary.json", "final/model.zip", "final/model.sidecar.npz"):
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
    from stable_baselines3 import PPO

    from eelenv.baselines.scoring import as_policy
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
    # (_sense_seed: derived from key and episode, rebuilt by set_state; tested in
    # tests/envs/test_sensing.py)
    rebuilt = {"_ones", "_M_state", "_M_read", "_sense_seed"}
    arrays = {k for k, v in vars(inner).items() if isinstance(v, np.ndarray)} - rebuilt
    assert arrays <= set(VECTOR_STATE_FIELDS.values())
    env.close()


def test_an_env_state_of_another_layout_is_refused():
    from eelenv.envs.sb3 import GardenEelSB3VecEnv
    from eelenv.envs.state import EnvState
    from eelenv.training.train import set_env_state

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
    from eelenv.envs.sb3 import GardenEelSB3VecEnv
    from eelenv.training.train import set_env_state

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
GardenEel-v1:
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
    yml = Path(__file__).resolve().parents[2] / "training" / "hyperparams" / "ppo.yml"
    out = subprocess.run(
        [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "GardenEel-v1",
         "--gym-packages", "eelenv", "-conf", str(yml), "-n", "2048", "--eval-freq", "-1",
         "-f", str(tmp_path)], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    cfg = next(tmp_path.glob("ppo/GardenEel-v1_*/GardenEel-v1/config.yml")).read_text()
    assert "log_std_init" in cfg  # our hyperparameters, not the Zoo's defaults


# -- untrusted files never run code (issue 15) --------------------------------------------
class _Payload:
    """Unpickling this runs ``touch <marker>``: what an attacker's pickle would do."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        import os

        return (os.system, (f"touch {self.marker}",))


def _live_payload(marker: Path) -> bytes:
    """The pickle, shown to be live: loading it does create the marker."""
    import pickle

    blob = pickle.dumps(_Payload(marker))
    pickle.loads(blob)  # noqa: S301 - the point: this is what must never happen on load
    assert marker.exists()
    marker.unlink()
    return blob


def _edit_zip(src: bytes, edit) -> bytes:
    """A copy of an SB3 zip whose ``data`` JSON went through ``edit``."""
    import io
    import zipfile

    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(src)) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            raw = zin.read(item.filename)
            if item.filename == "data":
                d = json.loads(raw)
                edit(d)
                raw = json.dumps(d).encode()
            zout.writestr(item, raw)
    return out.getvalue()


def _with_code(entry: str, blob: bytes):
    import base64

    def edit(d):
        d[entry] = {":type:": "<class 'function'>",
                    ":serialized:": base64.b64encode(blob).decode()}
    return edit


def test_a_policy_zip_with_code_in_lr_schedule_is_inert(reference_run, tmp_path):
    from eelenv.policies import load_model, load_policy, sidecar_path

    _, cfg, _ = reference_run
    src = Path(cfg.out) / "final" / "model.zip"
    marker = tmp_path / "pwned"
    evil = _edit_zip(src.read_bytes(), _with_code("lr_schedule", _live_payload(marker)))
    path = tmp_path / "evil.zip"
    path.write_bytes(evil)
    shutil.copy(sidecar_path(src), sidecar_path(path))
    # With the exported sidecar: refused, its sha256 names another file.
    with pytest.raises(ValueError, match="SHA-256 differs"):
        load_policy(path)
    # Loaded anyway: the edited entry is never decoded; the policy acts as the original.
    model = load_model(path, "ppo")
    assert not marker.exists()
    obs = np.random.default_rng(1).normal(size=(6, 17)).astype(np.float32)
    np.testing.assert_array_equal(model.predict(obs, deterministic=True)[0],
                                  load_policy(src).model.predict(obs, deterministic=True)[0])
    with pytest.raises(RuntimeError, match="learning_rate of .*evil.zip was not loaded"):
        model.lr_schedule(0.5)  # training a loaded policy fails visibly
    # A pickled entry the loader does not know is refused, naming it.
    path.write_bytes(_edit_zip(src.read_bytes(), _with_code("evil", _live_payload(marker))))
    with pytest.raises(ValueError, match="'evil' is stored as a pickle"):
        load_model(path, "ppo")
    assert not marker.exists()


def test_the_shipped_policies_load_without_unpickling():
    import stable_baselines3.common.save_util as su

    from eelenv.policies import load_policy, shipped_policy_path

    def refuse(*a, **kw):
        raise AssertionError("cloudpickle.loads was called")

    real = su.cloudpickle.loads
    su.cloudpickle.loads = refuse
    try:
        for scene in ("default", "forward"):
            pol = load_policy(shipped_policy_path(scene))
            assert pol.model.observation_space.shape == (17,)
            assert pol.model.policy_kwargs["net_arch"] == {"pi": [], "vf": [64, 64]}
    finally:
        su.cloudpickle.loads = real


def test_a_pickle_checkpoint_is_refused_and_never_loaded(reference_run, tmp_path):
    """The old exploit (a checkpoint whose pickle calls os.system), in every form it
    can take now: refused, marker never made."""
    import io

    from eelenv.io import sha256_hex

    tmp, cfg, _ = reference_run
    marker = tmp_path / "pwned"
    blob = _live_payload(marker)
    run = tmp_path / "run"
    _share_references(Path(cfg.out), run)
    cfg_r = TrainConfig.from_dict({**cfg.to_dict(), "out": str(run),
                                   "keep_checkpoints": False})
    (run / "config.json").write_text(json.dumps(cfg_r.to_dict()))
    # (a) the pickle as the checkpoint file: no content hash.
    (run / CHECKPOINT).write_bytes(blob)
    with pytest.raises(ValueError, match="no usable checkpoint.*no content hash"):
        with pytest.warns(RuntimeWarning, match="checkpoint not used"):
            train(cfg_r, resume=True)
    # (b) an .npz with a pickled (object) array and a correct hash: numpy refuses it.
    buf = io.BytesIO()
    np.savez(buf, state=np.array([_Payload(marker)], dtype=object))
    head = buf.getvalue()
    (run / CHECKPOINT).write_bytes(head[:-2] + (71).to_bytes(2, "little") + b"sha256="
                                   + sha256_hex(head[:-2] + (71).to_bytes(2, "little"))
                                   .encode())
    with pytest.raises(ValueError, match="not a readable .npz of plain arrays"):
        load_checkpoint(run / CHECKPOINT)
    # (c) a legacy checkpoint.pkl is not read at all.
    (run / CHECKPOINT).unlink()
    (run / "checkpoint.pkl").write_bytes(blob)
    with pytest.raises(ValueError, match="no checkpoint"):
        train(cfg_r, resume=True)
    assert not marker.exists()


def test_a_checkpoint_with_code_in_its_model_resumes_inert(reference_run, tmp_path):
    """An attacker can recompute the hash: a valid checkpoint whose model zip carries
    code in lr_schedule resumes, reaches the uninterrupted model, and runs nothing."""
    from eelenv.io import npz_bytes, read_npz

    tmp, cfg, _ = reference_run
    a = Path(cfg.out)
    marker = tmp_path / "pwned"
    blob = _live_payload(marker)
    arrays = read_npz(a / "checkpoints" / f"step_{128:010d}.npz")
    model = arrays["model.zip"].tobytes()
    arrays["model.zip"] = np.frombuffer(_edit_zip(model, _with_code("lr_schedule", blob)),
                                        np.uint8)
    b = tmp_path / "b"
    _share_references(a, b)
    cfg_b = TrainConfig.from_dict({**cfg.to_dict(), "out": str(b), "keep_checkpoints": False})
    (b / "config.json").write_text(json.dumps(cfg_b.to_dict()))
    (b / CHECKPOINT).write_bytes(npz_bytes(arrays))
    train(cfg_b, resume=True)
    assert not marker.exists()
    _assert_same(_final_state(a), _final_state(b))


@pytest.mark.parametrize("text", [
    "__import__('os').system('touch {m}')",
    "dict(norm_obs=__import__('os').system('touch {m}'))",
    "().__class__.__base__.__subclasses__()",
    "dict(norm_obs=True, **{{'x': 1}})",
    "[__import__('os').system('touch {m}') for _ in (1,)]",
    "(lambda: __import__('os').system('touch {m}'))()",
    "dict(norm_obs=True) if True else 0",
    # The escape from eval without builtins (the old parser): it did create the marker.
    "[c for c in ().__class__.__base__.__subclasses__() if c.__name__ == 'catch_warnings']"
    "[0]()._module.__builtins__['__import__']('os').system('touch {m}')",
])
def test_a_yaml_whose_normalize_is_an_expression_is_refused(tmp_path, text):
    marker = tmp_path / "pwned"
    p = tmp_path / "evil.yml"
    p.write_text(TINY.replace('"dict(norm_obs=True, norm_reward=True)"',
                              json.dumps(text.format(m=marker))))
    raw = load_hyperparams("ppo", path=p)
    with pytest.raises(ValueError, match=r"^normalize"):
        parse_zoo(raw)
    with pytest.raises(ValueError, match=r"^normalize"):
        TrainConfig(hyperparams=str(p)).spec()
    assert not marker.exists()


def test_policy_kwargs_accept_the_shipped_literals_and_nothing_else(tmp_path):
    import torch.nn as nn

    from eelenv.policies import parse_literal

    assert parse_literal("dict(log_std_init=-4, net_arch=dict(pi=[], vf=[64, 64]))",
                         "policy_kwargs") == {"log_std_init": -4,
                                              "net_arch": {"pi": [], "vf": [64, 64]}}
    assert parse_literal("{'activation_fn': nn.ReLU, 'ortho_init': False}", "k") == \
        {"activation_fn": nn.ReLU, "ortho_init": False}
    for bad, why in [("dict(activation_fn=nn.Module)", "nn.Module"),
                     ("dict(features_extractor_class=nn.Tanh)", "nn.Tanh"),
                     ("dict(activation_fn=nn.Tanh.__init__)", "nn.Tanh.__init__"),
                     ("dict(x=open('/etc/passwd'))", "open"),
                     ("dict(x=1 + 2)", "1 \\+ 2"), ("dict(x=b'raw')", "b'raw'"),
                     ("dict(x=1j)", "1j"), ("dict(", "not a literal"),
                     ("[" * 5000 + "]" * 5000, "")]:
        with pytest.raises(ValueError, match=f"^policy_kwargs.*{why}"):
            parse_literal(bad, "policy_kwargs")
    with pytest.raises(ValueError, match="normalize: unsupported VecNormalize keyword 'x'"):
        parse_zoo({"normalize": "dict(x=1)"})
    with pytest.raises(ValueError, match="normalize: norm_obs must be bool"):
        parse_zoo({"normalize": "dict(norm_obs=1)"})
    with pytest.raises(ValueError, match="policy must be 'MlpPolicy'"):
        parse_zoo({"policy": "CnnPolicy"})
    with pytest.raises(ValueError, match="learning_rate: only 'lin_<value>'"):
        parse_zoo({"learning_rate": "lin_x"})
    with pytest.raises(ValueError, match="^policy_kwargs"):
        parse_zoo({"policy_kwargs": "__import__('os')"})


# -- faults: damaged checkpoints, a second --resume ------------------------------------
def test_damaged_checkpoints_are_named_and_the_previous_one_is_used(reference_run, tmp_path,
                                                                  damaged):
    from eelenv.training.train import PREVIOUS, latest_checkpoint

    tmp, cfg, _ = reference_run
    a = Path(cfg.out)
    good = (a / "checkpoints" / f"step_{192:010d}.npz").read_bytes()
    for name, bad in damaged(good, seed=15).items():
        path = tmp_path / name.replace(" ", "_") / CHECKPOINT
        path.parent.mkdir()
        path.write_bytes(bad)
        with pytest.raises(ValueError, match=str(path)) as e:
            load_checkpoint(path)
        assert "Traceback" not in str(e.value)
        with pytest.raises(ValueError, match="no usable checkpoint"):
            with pytest.warns(RuntimeWarning, match=str(path)):
                latest_checkpoint(path.parent)
    # The newest damaged, the previous one good: resume from it, reach the same model.
    b = tmp_path / "b"
    _share_references(a, b)
    cfg_b = TrainConfig.from_dict({**cfg.to_dict(), "out": str(b), "keep_checkpoints": False})
    (b / "config.json").write_text(json.dumps(cfg_b.to_dict()))
    shutil.copy(a / "checkpoints" / f"step_{128:010d}.npz", b / PREVIOUS)
    (b / CHECKPOINT).write_bytes(damaged(good, seed=15)["64 flipped bytes"])
    with pytest.warns(RuntimeWarning, match=f"{b / CHECKPOINT}.*corrupt"):
        train(cfg_b, resume=True)
    _assert_same(_final_state(a), _final_state(b))
    assert load_checkpoint(b / PREVIOUS)["step"] == 192  # rotated as the run went on


def test_a_second_run_on_a_locked_folder_is_refused(reference_run, tmp_path):
    import os

    from eelenv.training.train import lock_run

    tmp, cfg, _ = reference_run
    out = Path(cfg.out)
    before = (out / "progress.csv").read_bytes()
    fd = lock_run(out)  # as a running `--resume` holds it
    try:
        with pytest.raises(ValueError, match="in use by another training run"):
            train(cfg, resume=True)
        done = subprocess.run([sys.executable, "-m", "eelenv.training.train", "--out",
                               str(out), "--resume", "--no-progress"], capture_output=True,
                              text=True, timeout=300)
    finally:
        os.close(fd)
    assert done.returncode == 1, done.stderr
    assert done.stderr.count("\n") == 1 and "in use by another training run" in done.stderr
    assert (out / "progress.csv").read_bytes() == before


# -- the training command line (issue 16) -----------------------------------------------
def _cli(args: list[str], capsys) -> tuple[int, str]:
    from eelenv.training.train import main

    try:
        code = main(args)
    except SystemExit as e:
        code = e.code
    return code, capsys.readouterr().err


@pytest.mark.parametrize("args, flag", [
    (["--timesteps", "0"], "argument --timesteps: must be at least 1"),
    (["--timesteps", "1.5"], "argument --timesteps: must be a whole number"),
    (["--timesteps", "1e30"], "argument --timesteps: must be at most 10000000000000"),
    (["--scene", "defualt"], "--scene: scene must be one of ['default', 'forward', "),
    (["--scene-kwargs", '{"flow_amplitud": 0.05}'], "--scene-kwargs: unknown scene field"),
    (["--scene-kwargs", '{"flow_amplitude": -1}'], "--scene-kwargs: flow_amplitude must be"),
    (["--scene-kwargs", "[1]"], "argument --scene-kwargs: expected a JSON object"),
    (["--eval-episodes", "1"], "--eval-episodes: eval_episodes must be at least 2"),
    (["--algo", "dqn"], "argument --algo: invalid choice"),
    (["--resume"], "--resume: no checkpoint"),
])
def test_bad_flags_give_one_line_naming_the_flag(tmp_path, capsys, args, flag):
    code, err = _cli(["--out", str(tmp_path / "r"), *args], capsys)
    assert code == 2
    assert err.count("\n") == 1 and flag in err, err
    assert err.startswith("python -m eelenv.training.train: error: ")
    assert not (tmp_path / "r" / "config.json").exists()


@pytest.mark.parametrize("error", ["CheckpointError", "Busy"])
def test_a_run_that_cannot_start_is_one_line_by_its_type_not_its_words(
        tmp_path, capsys, monkeypatch, error):
    """``main`` tells a run that cannot start or resume (a checkpoint that does not fit,
    a folder in use) by the error's type: a message without the word "checkpoint" is
    one line and exit 1 too, and any other ValueError is not swallowed."""
    from eelenv.io import Busy
    from eelenv.training import train as train_module
    from eelenv.training.checkpoint import CheckpointError

    kind = {"CheckpointError": CheckpointError, "Busy": Busy}[error]

    def refuse(cfg, resume=False):
        raise kind("replay buffer (8, 3) does not fit this run's (16, 3)")

    monkeypatch.setattr(train_module, "train", refuse)
    code, err = _cli(["--out", str(tmp_path / "r")], capsys)
    assert code == 1 and err.count("\n") == 1 and "does not fit this run's" in err, err

    def bug(cfg, resume=False):
        raise ValueError("a bug, not a refused run")

    monkeypatch.setattr(train_module, "train", bug)
    with pytest.raises(ValueError, match="a bug"):
        _cli(["--out", str(tmp_path / "r")], capsys)


def test_a_bad_yaml_or_saved_config_is_one_line_naming_the_flag(tmp_path, capsys):
    p = tmp_path / "bad.yml"
    for text, says in [(TINY.replace("n_steps: 16", "n_steps: 16\n  env_wrapper: x"),
                        "'env_wrapper' is not supported"),
                       ("GardenEel-v1: [unclosed", "not valid YAML"),
                       ("GardenEel-v1:\n  n_envs: !!python/object/apply:os.system [ls]",
                        "not valid YAML"),
                       (None, "cannot read")]:
        if text is None:
            p.unlink()
        else:
            p.write_text(text)
        code, err = _cli(["--out", str(tmp_path / "r"), "--hyperparams", str(p)], capsys)
        assert code == 2 and err.count("\n") == 1, err
        assert "--hyperparams: " in err and says in err, err
    run = tmp_path / "run"
    run.mkdir()
    (run / CHECKPOINT).write_bytes(b"x")
    (run / "config.json").write_text("{not json")
    code, err = _cli(["--out", str(run), "--resume"], capsys)
    assert code == 2 and err.count("\n") == 1 and "not a readable run config" in err, err


def test_help_has_a_working_example_and_every_flag_its_help_and_default():
    import shlex

    from eelenv.training.train import build_parser

    ap = build_parser()
    for act in ap._actions:
        if act.dest in ("help",):
            continue
        assert act.help, act.dest
        assert "default" in act.help or act.required or act.dest == "resume", act.dest
    text = ap.format_help()
    assert "(default: 200000)" in text and "(default: 'ppo')" in text
    examples = text.split("examples:")[1].replace("\\\n", " ")
    lines = [ln.split("#")[0].strip() for ln in examples.strip().splitlines()]
    assert len(lines) == 3
    for ln in lines:
        words = shlex.split(ln)
        assert words[:3] == ["python", "-m", "eelenv.training.train"], ln
        ap.parse_args(words[3:])  # every example parses (exit 2 otherwise)
    done = subprocess.run([sys.executable, "-m", "eelenv.training.train", "--help"],
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stderr == ""
    assert "examples:" in done.stdout and "(default: 200000)" in done.stdout


@pytest.mark.slow
def test_benchmark_script_runs_in_the_venv_from_anywhere(tmp_path):
    """``bash training/benchmark.sh`` as the README writes it, with a PATH whose python
    has no torch: it must use the repository's .venv."""
    hp = tmp_path / "tiny.yml"
    hp.write_text(TINY)
    env = {"PATH": "/usr/bin:/bin", "HOME": str(Path.home()), "OPENBLAS_NUM_THREADS": "1",
           "SCENES": "forward", "SEEDS": "0", "FORWARD_STEPS": "128", "EVAL_FREQ": "0",
           "EXTRA_ARGS": f"--hyperparams {hp} --eval-episodes 2"}
    done = subprocess.run(["bash", str(ROOT / "training" / "benchmark.sh"), "runs/b"],
                          cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads((tmp_path / "runs/b/ppo-forward-0/summary.json").read_text())
    assert summary["steps"] == 128 and summary["config"]["scene"] == "forward"
    again = subprocess.run(["bash", str(ROOT / "training" / "benchmark.sh"), "runs/b"],
                           cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0 and "steps" not in again.stdout  # finished runs are skipped


def test_summarize_reads_the_runs_it_is_given(reference_run, tmp_path, capsys):
    from eelenv.training.summarize import collect, main

    tmp, cfg, summary = reference_run
    runs = collect(Path(cfg.out).parent)
    row = next(r for r in runs["default"] if r["run"] == Path(cfg.out).name)
    assert row["seed"] == 3 and row["steps"] == 256
    assert row["score"] == summary["final"]["score"]
    refs = summary["references"]
    cp, ce = refs["passive"]["cost_rate"], refs["expert"]["cost_rate"]
    assert row["lqr"] == pytest.approx((cp - refs["lqr"]["cost_rate"]) / (cp - ce), rel=1e-12)
    assert main([str(Path(cfg.out).parent)]) == 0
    out = capsys.readouterr().out
    assert "scene 'default'" in out and f"{summary['final']['score']:.4g}" in out
    assert main([str(tmp_path)]) == 1
    assert "no summary.json" in capsys.readouterr().out


def test_summarize_table_on_hand_made_runs(tmp_path, capsys):
    """Two hand-written runs of one scene: the normalised scores, the mean ± std row
    and the missing time-to-target are the numbers worked out here by hand."""
    from eelenv.io import atomic_write_json
    from eelenv.training.summarize import collect, main

    refs = {"passive": {"cost_rate": 2.0}, "expert": {"cost_rate": 1.0},
            "lqr": {"cost_rate": 1.25}, "proprioceptive": {"cost_rate": 1.5}}
    for seed, score, reached in ((0, 0.5, {"step": 100, "seconds": 3.0}), (1, 0.9, None)):
        atomic_write_json(tmp_path / f"ppo-default-{seed}" / "summary.json", {
            "config": {"scene": "default", "seed": seed}, "steps": 1000,
            "train_seconds": 10.0 + seed, "references": refs, "reached_target": reached,
            "final": {"cost_rate": 2.0 - score, "survival": 1.0, "score": score},
            "best_eval": {"score": score + 0.05}, "best_on_validation": None,
            "target_score": 0.8})
    rows = collect(tmp_path)["default"]
    assert [r["seed"] for r in rows] == [0, 1]
    # (c_passive − c) / (c_passive − c_expert): LQR (2 − 1.25)/1 = 0.75, proprio 0.5.
    assert rows[0]["lqr"] == 0.75 and rows[0]["proprioceptive"] == 0.5
    assert rows[0]["steps_to_target"] == 100 and math.isnan(rows[1]["steps_to_target"])
    assert math.isnan(rows[0]["chosen"])
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "LQR 1.250 (score 0.750)" in out and "proprioceptive 1.500 (score 0.500)" in out
    mean = next(line for line in out.splitlines() if "mean±std" in line).split()
    # score: mean 0.7, std (population) 0.2; steps_to_target: one finite value of two.
    assert mean[1:3] == ["0.7±0.2", "(2/2)"]
    assert "100±0" in mean and "(1/2)" in mean


def test_ship_picks_the_lowest_validation_cost_and_stock_sb3_loads_it(reference_run, tmp_path,
                                                                      capsys):
    """Two runs of one scene: the one with the lower validation cost ships, folded, and
    stock ``PPO.load`` on raw observations acts as the unfolded policy does."""
    from stable_baselines3 import PPO

    from eelenv.policies import load_policy, shipped_algo
    from eelenv.training.ship import choose, main

    tmp, cfg, summary = reference_run
    a = Path(cfg.out)
    b = tmp_path / "b"
    shutil.copytree(a, b)
    rows = (b / "eval.csv").read_text().splitlines()
    head = rows[0].split(",")
    i = head.index("best_val_cost_rate")
    last = rows[-1].split(",")
    last[i] = repr(float(last[i]) / 2)  # b now validates better
    (b / "eval.csv").write_text("\n".join([*rows[:-1], ",".join(last)]) + "\n")
    best, cands = choose([a, b])
    assert best["run"] == b and len(cands) == 2
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "sac_default.zip").write_bytes(b"old")  # another algorithm's file
    assert main([str(a), str(b), "--data", str(tmp_path / "data"), "--no-incumbent"]) == 0
    out = capsys.readouterr().out
    assert "replaced the sac policy" in out and "<- chosen" in out
    dst = tmp_path / "data" / "ppo_default.zip"
    assert not (tmp_path / "data" / "sac_default.zip").exists() and shipped_algo(dst) == "ppo"
    text = (tmp_path / "data" / "ppo_default.command.txt").read_text()
    assert "folded (this file)" in text and "unfolded" in text
    from eelenv.envs.garden_eel import GardenEelEnv
    from eelenv.tasks import scene_of

    env = GardenEelEnv(scene=scene_of("default"))
    obs, _ = env.reset(seed=1_000_000)
    ref = load_policy(b / "best" / "model.zip")
    stock = PPO.load(dst, device="cpu")
    for _ in range(20):
        a_ref, _ = ref.predict(obs, deterministic=True)
        a_st, _ = stock.predict(obs, deterministic=True)
        np.testing.assert_allclose(a_st, a_ref, rtol=1e-4, atol=1e-5)
        obs, _, term, trunc, _ = env.step(a_ref)
        if term or trunc:
            break
    with pytest.raises(SystemExit):
        main([str(a), str(tmp_path)])  # not a run folder: an error naming it
    assert "not a finished train.py run" in capsys.readouterr().err
    # The shipped policy competes: a run validating worse than it writes nothing; the
    # shipped file's validation cost is the same model's as b's true one (a's).
    worse = tmp_path / "worse"
    shutil.copytree(a, worse)
    last = rows[-1].split(",")
    last[i] = repr(float(last[i]) * 1.5)
    (worse / "eval.csv").write_text("\n".join([*rows[:-1], ",".join(last)]) + "\n")
    before = (tmp_path / "data" / "ppo_default.command.txt").read_text()
    assert main([str(worse), "--data", str(tmp_path / "data")]) == 0
    out = capsys.readouterr().out
    assert "ppo shipped: validation cost" in out and "it stays, nothing written" in out
    assert (tmp_path / "data" / "ppo_default.command.txt").read_text() == before
    # ... and b, whose recorded cost is half that, replaces it and says what it beat.
    assert main([str(b), "--data", str(tmp_path / "data")]) == 0
    assert "the policy shipped before (ppo_default.zip)" in \
        (tmp_path / "data" / "ppo_default.command.txt").read_text()


# -- hostile hyperparameter files (issue 25, items 8 and 9) ---------------------------
def _alias_bomb(levels: int = 9) -> str:
    """The "billion laughs" in YAML: each level a list of nine aliases of the last
    (9**9 ≈ 387 M leaves in a few hundred bytes)."""
    names = "abcdefghij"
    lines = ['a: &a ["lol"]']
    for prev, name in zip(names, names[1:levels + 1]):
        lines.append(f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]")
    return "\n".join(lines) + f"\nGardenEel-v1:\n  gamma: *{names[levels]}\n"


def test_a_yaml_alias_bomb_is_refused_and_a_real_file_still_loads(tmp_path):
    from eelenv.training.config import MAX_YAML_BYTES, MAX_YAML_NODES

    p = tmp_path / "bomb.yml"
    p.write_text(_alias_bomb())
    assert p.stat().st_size < 400
    with pytest.raises(ValueError, match=rf"{p}: .*aliases.*more than {MAX_YAML_NODES}"):
        load_hyperparams("ppo", path=p)
    with pytest.raises(ValueError, match=rf"{p}: .*more than {MAX_YAML_NODES}"):
        TrainConfig(hyperparams=str(p)).spec()  # the entry key is looked up too
    big = tmp_path / "big.yml"
    big.write_text(TINY + "#" * MAX_YAML_BYTES)
    with pytest.raises(ValueError, match=rf"{big}: .*larger than {MAX_YAML_BYTES} bytes"):
        load_hyperparams("ppo", path=big)
    ok = tmp_path / "tiny.yml"
    ok.write_text(TINY + "\nanchor: &x 16\nOther-v0:\n  n_steps: *x\n")
    assert load_hyperparams("ppo", path=ok)["n_steps"] == 16
    assert load_hyperparams("ppo", "Other-v0", path=ok) == {"n_steps": 16}
    for algo in ("ppo", "sac", "td3", "tqc", "recurrentppo"):
        assert load_hyperparams(algo)["n_envs"] >= 1  # the shipped files


_BAD_HYPERPARAMS = [
    ({"bogus_kw": 1}, "bogus_kw: not a keyword argument of PPO"),
    ({"device": "cuda"}, "device: set by the run"),
    ({"seed": 5}, "seed: set by the run"),
    ({"env": "x"}, "env: set by the run"),
    ({"verbose": 1}, "verbose: set by the run"),
    ({"policy_kwargs": "dict(optimizer_class='torch.optim.Adam')"},
     "policy_kwargs.optimizer_class: a class cannot be named"),
    ({"policy_kwargs": "dict(features_extractor_class='x.y')"},
     "policy_kwargs.features_extractor_class: a class cannot be named"),
    ({"policy_kwargs": "dict(bogus=1)"}, "policy_kwargs.bogus: not a keyword argument"),
    ({"policy_kwargs": "dict(net_arch=[0])"}, "policy_kwargs.net_arch"),
    ({"policy_kwargs": "dict(net_arch=[200000, 200000])"}, "policy_kwargs.net_arch"),
    ({"n_steps": 0}, "n_steps must be at least 1"),
    ({"n_steps": 1.5}, "n_steps must be a whole number"),
    ({"batch_size": -2}, "batch_size must be at least 1"),
    ({"n_epochs": "x"}, "n_epochs must be a whole number"),
    ({"gamma": math.inf}, "gamma must be"),
    ({"gamma": 1.5}, "gamma must be"),
    ({"gae_lambda": -0.1}, "gae_lambda must be"),
    ({"learning_rate": math.nan}, "learning_rate must be"),
    ({"learning_rate": -1e-3}, "learning_rate must be"),
    ({"learning_rate": "lin_-3e-4"}, "learning_rate must be"),
    ({"clip_range": 0}, "clip_range must be"),
    ({"ent_coef": -0.1}, "ent_coef must be"),
    ({"ent_coef": "auto_0.1"}, "ent_coef 'auto_0.1': a learned entropy coefficient is"),
    ({"max_grad_norm": math.inf}, "max_grad_norm must be"),
    ({"normalize": "dict(norm_obs=True, epsilon=-1e-8)"}, "normalize: epsilon must be"),
    ({"normalize": "dict(norm_obs=True, clip_obs=-10.0)"}, "normalize: clip_obs must be"),
    ({"normalize": "dict(norm_obs=True, gamma=2.0)"}, "normalize: gamma must be"),
    ({"n_envs": 10 ** 6}, "n_envs must be at most"),
    ({"use_sde": "yes"}, "use_sde must be"),
    ({"target_kl": -1.0}, "target_kl must be"),
]


@pytest.mark.parametrize("entry, says", _BAD_HYPERPARAMS)
def test_bad_hyperparameters_are_refused_before_the_run_folder_is_made(tmp_path, entry,
                                                                      says):
    import yaml

    doc = yaml.safe_load(TINY)
    doc[ENV_ID].update(entry)
    hp = tmp_path / "bad.yml"
    hp.write_text(yaml.safe_dump(doc))
    out = tmp_path / "run"
    cfg = TrainConfig(out=str(out), hyperparams=str(hp), eval_episodes=2, progress=False)
    with pytest.raises(ValueError, match=f"^{re.escape(says)}"):
        train(cfg)
    assert not out.exists()


def test_a_yaml_entry_that_is_not_a_mapping_is_refused(tmp_path):
    hp = tmp_path / "bad.yml"
    out = tmp_path / "run"
    for text in ("GardenEel-v1: [1, 2]", "GardenEel-v1: 5", "GardenEel-v1: abc",
                 "GardenEel-v1:\n  - [n_steps, 8]"):
        hp.write_text(text)
        with pytest.raises(ValueError, match=rf"{hp}: the entry 'GardenEel-v1' must be a "
                                             rf"mapping"):
            train(TrainConfig(out=str(out), hyperparams=str(hp), progress=False))
        assert not out.exists()


def test_the_hyperparameter_check_accepts_every_shipped_entry():
    import yaml

    from eelenv.training.config import check_hyperparams

    for algo in ("ppo", "sac", "td3", "tqc", "recurrentppo"):
        doc = yaml.safe_load((HYPERPARAMS_DIR / f"{algo}.yml").read_text())
        for key in doc:
            spec = parse_zoo(load_hyperparams(algo, key), algo)
            check_hyperparams(spec)  # no error



# -- checkpoints whose hash was recomputed over wrong content (issue 25, item 15) -----
def _edited_checkpoint(src: Path, dst: Path, state=None, **arrays) -> Path:
    """``src`` with its JSON part edited by ``state`` and arrays replaced (None deletes
    one), written with a correct hash, as anyone can."""
    from eelenv.io import npz_bytes, read_npz

    a = dict(read_npz(src))
    if state is not None:
        s = json.loads(a["state.json"].tobytes().decode())
        state(s)
        a["state.json"] = np.frombuffer(json.dumps(s).encode(), np.uint8)
    for k, v in arrays.items():
        k = k.replace("__", "/")
        if v is None:
            a.pop(k)
        else:
            a[k] = v
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_bytes(npz_bytes(a))
    return dst


def _set(path: str, value):
    def edit(s):
        *head, last = path.split(".")
        d = s
        for k in head:
            d = d[k]
        d[last] = value
    return edit


_BAD_CONTENT = [
    (dict(state=_set("callbacks", {})), "callbacks"),
    (dict(state=_set("callbacks", [])), "callbacks"),
    (dict(state=_set("callbacks.eval", {"history": []})), "callbacks.eval"),
    (dict(state=_set("callbacks.eval.history", "x")), "callbacks.eval.history"),
    (dict(state=_set("callbacks.eval.next_eval", "x")), "callbacks.eval.next_eval"),
    (dict(state=_set("callbacks.eval.best_val", None)), "callbacks.eval.best_val"),
    (dict(state=_set("callbacks.eval.reached", 5)), "callbacks.eval.reached"),
    (dict(state=_set("callbacks.checkpoint.next_save", "x")), "callbacks.checkpoint"),
    (dict(state=_set("rollout.ep_info_buffer.maxlen", "x")), "rollout.ep_info_buffer.maxlen"),
    (dict(state=_set("rollout.ep_info_buffer.maxlen", 0)), "rollout.ep_info_buffer.maxlen"),
    (dict(state=_set("rollout.ep_info_buffer.keys", ["l", "zz"])),
     "rollout.ep_info_buffer"),
    (dict(state=_set("rollout.ep_info_buffer.keys", 5)), "rollout.ep_info_buffer.keys"),
    (dict(state=_set("rollout", {})), "rollout"),
    (dict(state=_set("elapsed", "abc")), "elapsed"),
    (dict(state=_set("elapsed", -1.0)), "elapsed"),
    (dict(state=_set("step", "abc")), "step"),
    (dict(state=_set("step", -64)), "step"),
    (dict(state=_set("config", "x")), "config"),
    (dict(env__xi=np.full(4, np.nan)), "env/xi"),
    (dict(vecnormalize__obs_rms__var=-np.ones(17)), "vecnormalize/obs_rms.var"),
    (dict(model___last_obs=np.full((4, 17), np.nan, np.float32)), "model/_last_obs"),
]


@pytest.mark.parametrize("edit, entry", _BAD_CONTENT)
def test_checkpoint_content_is_checked_after_the_hash(reference_run, tmp_path, edit, entry):
    tmp, cfg, _ = reference_run
    src = Path(cfg.out) / "checkpoints" / f"step_{128:010d}.npz"
    edit = {k.replace("vecnormalize__obs_rms__var", "vecnormalize/obs_rms.var"): v
            for k, v in edit.items()}
    path = _edited_checkpoint(src, tmp_path / CHECKPOINT, **edit)
    with pytest.raises(ValueError, match=rf"^{re.escape(str(path))}: {re.escape(entry)}"):
        load_checkpoint(path)


def test_a_checkpoint_that_does_not_fit_the_run_falls_back_to_the_previous(reference_run,
                                                                           tmp_path):
    """Content the file alone cannot judge (a last observation of another shape) is
    checked against the run's env; the newest such is skipped with a warning and the
    run resumes from the previous one, reaching the uninterrupted model."""
    from eelenv.training.train import PREVIOUS

    tmp, cfg, _ = reference_run
    a = Path(cfg.out)
    b = tmp_path / "b"
    _share_references(a, b)
    cfg_b = TrainConfig.from_dict({**cfg.to_dict(), "out": str(b), "keep_checkpoints": False})
    (b / "config.json").write_text(json.dumps(cfg_b.to_dict()))
    shutil.copy(a / "checkpoints" / f"step_{128:010d}.npz", b / PREVIOUS)
    _edited_checkpoint(a / "checkpoints" / f"step_{192:010d}.npz", b / CHECKPOINT,
                       model___last_obs=np.zeros((4, 5), np.float32))
    with pytest.warns(RuntimeWarning, match=rf"{b / CHECKPOINT}: model/_last_obs"):
        train(cfg_b, resume=True)
    _assert_same(_final_state(a), _final_state(b))


def test_defaults_check_trains_on_the_threads_it_is_given(monkeypatch):
    """SB3 with library defaults runs on one torch thread unless told otherwise (torch's
    own default is 8-10x slower for these networks on a 2-core machine)."""
    import torch

    from eelenv.baselines.scoring import DEFAULT_SEEDS
    from eelenv.training.defaults_check import run_one

    seen = []
    real = torch.set_num_threads
    monkeypatch.setattr(torch, "set_num_threads", lambda n: (seen.append(n), real(n)))
    before = torch.get_num_threads()
    try:
        r = run_one("sac", "forward", 0, 8, DEFAULT_SEEDS[:2])
    finally:
        real(before)
    assert seen == [1] and r["threads"] == 1 and r["steps"] == 8
    assert 0.0 <= r["survival"] <= 1.0 and np.isfinite(r["cost_rate"])
