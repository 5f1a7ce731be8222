"""Train PPO or SAC on the native batched ``GardenEel-v0`` (one command per run).

    python -m eelenv.training.train --algo ppo --scene default --seed 0 --timesteps 5000000 \
        --out runs/ppo-default-0
    python -m eelenv.training.train --out runs/ppo-default-0 --resume   # after a kill

The run folder holds ``config.json`` (the :class:`~training.config.TrainConfig`),
``checkpoint.pkl`` (written atomically at rollout boundaries: the model with its
optimiser state, the VecNormalize statistics, the step count, the state of every
env copy and wrapper, the RNG states of torch/NumPy/Python and of the callbacks),
``progress.csv`` and TensorBoard events (if tensorboard is installed) from SB3's
logger, ``eval.csv`` (expert-normalised score on held-out seeds over training),
``references.json`` (the baselines' costs on those seeds), ``final/model.zip``
with its ``model.vecnormalize.npz`` and ``summary.json``.

``--resume`` continues from ``checkpoint.pkl`` and reaches the same final model
as an uninterrupted run (same machine, one thread): nothing is redone or lost.
"""

from __future__ import annotations

import argparse
import copy
import csv
import io
import json
import pickle
import random
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .config import TrainConfig

__all__ = ["env_state", "load_checkpoint", "main", "set_env_state", "train"]

CHECKPOINT = "checkpoint.pkl"
#: 2: the batched env's state layout (two buffers, stream seeds, a ring of starts).
_CHECKPOINT_VERSION = 2
#: Config fields a resumed run may change (they do not alter what is learnt).
_RESUMABLE = ("timesteps", "progress", "eval_freq", "checkpoint_freq", "keep_checkpoints")


# -- env and RNG state ----------------------------------------------------------------
def _layers(venv: Any) -> Iterator[Any]:
    """VecNormalize → VecMonitor → SB3 adapter → native batched env."""
    layer = venv
    while layer is not None:
        yield layer
        layer = getattr(layer, "venv", None)


def _state_types() -> tuple[type, ...]:
    from stable_baselines3.common.running_mean_std import RunningMeanStd

    return (np.ndarray, np.random.Generator, np.generic, RunningMeanStd, bool, int, float)


def env_state(venv: Any) -> list[dict[str, Any]]:
    """Every array, generator, running statistic and number of every layer.

    That is the whole mutable state of the batched env (shapes, flow, noise keys,
    episode counters, step counts), the adapter, VecMonitor's episode sums and
    VecNormalize's statistics and discounted returns; the rest (task matrices,
    spaces, scene) is rebuilt identically from the config.
    """
    types = _state_types()
    return [{k: copy.deepcopy(v) for k, v in vars(layer).items() if isinstance(v, types)}
            for layer in _layers(venv)]


def _layout(d: dict[str, Any]) -> dict[str, tuple[tuple[int, ...], Any]]:
    """Names, shapes and dtypes of the arrays (the rest is made lazily, e.g. the RNG)."""
    return {k: (v.shape, v.dtype) for k, v in d.items() if isinstance(v, np.ndarray)}


def set_env_state(venv: Any, state: list[dict[str, Any]]) -> None:
    """Restore :func:`env_state` into ``venv``. For the batched GardenEel env, whose
    arrays are all made at construction, a state whose array names, shapes or dtypes
    differ from the env's own (another env version, another number of copies) is
    refused, naming the difference, before anything is set. (Wrapper layers such as
    VecNormalize make some arrays lazily, so they are not compared.)"""
    from eelenv.envs.vector import GardenEelVectorEnv

    layers = list(_layers(venv))
    if len(layers) != len(state):
        raise ValueError(f"checkpoint has {len(state)} env layers, the run has {len(layers)}")
    for i, (layer, d) in enumerate(zip(layers, state)):
        if not isinstance(layer, GardenEelVectorEnv):
            continue
        have = _layout(vars(layer))
        want = _layout(d)
        if have != want:
            diff = sorted(k for k in set(have) | set(want) if have.get(k) != want.get(k))
            raise ValueError(f"checkpoint env state does not fit this env: layer {i} "
                             f"({type(layer).__name__}) differs in {diff[:5]} "
                             f"(checkpoint {[want.get(k) for k in diff[:2]]}, "
                             f"env {[have.get(k) for k in diff[:2]]})")
    for layer, d in zip(layers, state):
        for k, v in d.items():
            setattr(layer, k, copy.deepcopy(v))


def _rng_state() -> dict[str, Any]:
    import torch

    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),  # noqa: NPY002 - SB3 seeds it
            "random": random.getstate()}


def _set_rng_state(d: dict[str, Any]) -> None:
    import torch

    torch.set_rng_state(d["torch"])
    np.random.set_state(d["numpy"])  # noqa: NPY002 - the global state SB3 seeds
    random.setstate(d["random"])


# -- checkpoints ------------------------------------------------------------------------
def load_checkpoint(path: str | Path) -> dict[str, Any]:
    with open(path, "rb") as f:
        ck = pickle.load(f)
    if ck.get("version") != _CHECKPOINT_VERSION:
        raise ValueError(f"{path}: checkpoint version {ck.get('version')!r}, expected "
                         f"{_CHECKPOINT_VERSION}")
    return ck


def _write_checkpoint(out: Path, model: Any, cfg: TrainConfig, callbacks: dict[str, Any],
                      clock: Any) -> None:
    from eelenv.io import atomic_write_bytes

    buf = io.BytesIO()
    model.save(buf)  # policy, optimiser state, step count, last obs, episode buffer
    ck = {"version": _CHECKPOINT_VERSION, "step": int(model.num_timesteps),
          "model": buf.getvalue(), "env": env_state(model.get_env()), "rng": _rng_state(),
          "callbacks": {k: cb.state_dict() for k, cb in callbacks.items()},
          "elapsed": clock.elapsed(), "config": cfg.to_dict()}
    if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
        ck["replay_buffer"] = pickle.dumps(model.replay_buffer)  # SAC only
    payload = pickle.dumps(ck, protocol=pickle.HIGHEST_PROTOCOL)
    atomic_write_bytes(out / CHECKPOINT, payload)
    if cfg.keep_checkpoints:
        atomic_write_bytes(out / "checkpoints" / f"step_{model.num_timesteps:010d}.pkl",
                           payload)


# -- logging --------------------------------------------------------------------------
def _logger(out: Path, resume_step: int | None) -> Any:
    """SB3 logger to CSV, log.txt and TensorBoard (when installed).

    SB3 truncates progress.csv on open; a resumed run first keeps the rows up to
    its checkpoint (rows written after it, by the killed process, are dropped).
    """
    from stable_baselines3.common.logger import CSVOutputFormat, configure

    kept: list[list[str]] = []
    header: list[str] = []
    path = out / "progress.csv"
    if resume_step is not None and path.exists():
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
        if rows:
            header = rows[0]
            col = header.index("time/total_timesteps") if "time/total_timesteps" in \
                header else None
            for r in rows[1:]:
                if col is None or (r[col] and float(r[col]) <= resume_step):
                    kept.append(r)
    formats = ["csv", "log"]
    try:
        import tensorboard  # noqa: F401

        formats.append("tensorboard")
    except ImportError:
        pass
    logger = configure(str(out), formats)
    if header:
        for fmt in logger.output_formats:
            if isinstance(fmt, CSVOutputFormat):
                w = csv.writer(fmt.file)
                w.writerow(header)
                w.writerows(kept)
                fmt.file.flush()
                fmt.keys = list(header)
    return logger


# -- the run ----------------------------------------------------------------------------
def _build_env(cfg: TrainConfig, spec: Any, scene: Any) -> Any:
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    from eelenv.envs.sb3 import GardenEelSB3VecEnv

    venv: Any = VecMonitor(GardenEelSB3VecEnv(num_envs=spec.n_envs, scene=scene))
    if spec.normalize is not None:
        venv = VecNormalize(venv, **spec.normalize)
    return venv


def _export(model: Any, vn: Any, path: Path, algo: str) -> None:
    from eelenv.policies import export_policy

    norm = vn is not None and vn.norm_obs
    export_policy(model, vn.obs_rms if norm else None, path, algo,
                  clip_obs=vn.clip_obs if vn is not None else 10.0,
                  epsilon=vn.epsilon if vn is not None else 1e-8)


def _algo(name: str) -> Any:
    from stable_baselines3 import PPO, SAC

    return {"ppo": PPO, "sac": SAC}[name]


def _resolve(cfg: TrainConfig, resume: bool) -> TrainConfig:
    out = Path(cfg.out)
    saved = out / "config.json"
    if resume:
        if not (out / CHECKPOINT).exists():
            raise ValueError(f"--resume: no {CHECKPOINT} in {out}")
        old = TrainConfig.from_json(saved)
        bad = [k for k, v in cfg.to_dict().items()
               if k not in _RESUMABLE and k != "out" and v != getattr(old, k)]
        if bad:
            raise ValueError(f"--resume: config differs from {saved} in {bad}")
        return cfg
    if (out / CHECKPOINT).exists():
        raise ValueError(f"{out} already holds a run; pass --resume to continue it "
                         f"or choose another --out")
    return cfg


def train(cfg: TrainConfig, *, resume: bool = False) -> dict[str, Any]:
    """Run (or resume) one training run; returns the summary (also ``summary.json``)."""
    import torch
    from eelenv.baselines.scoring import DEFAULT_SEEDS, evaluate

    from eelenv.io import atomic_write_bytes
    from eelenv.tasks import scene_of

    from .callbacks import (
        VALIDATION_SEEDS,
        Checkpointer,
        Clock,
        ProgressBar,
        ScoreEval,
        live_policy,
        normalised,
        references,
    )
    from eelenv.policies import load_policy

    torch.set_num_threads(cfg.threads)
    cfg = _resolve(cfg, resume)
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    spec = cfg.spec()
    scene = scene_of(cfg.scene, **(cfg.scene_kwargs or {}))
    seeds = DEFAULT_SEEDS[:cfg.eval_episodes] if cfg.eval_episodes <= len(DEFAULT_SEEDS) \
        else tuple(range(DEFAULT_SEEDS[0], DEFAULT_SEEDS[0] + cfg.eval_episodes))
    ref_path = out / "references.json"
    if ref_path.exists():
        refs = json.loads(ref_path.read_text())
    else:
        refs = references(scene, seeds)
        atomic_write_bytes(ref_path, json.dumps(refs, indent=1).encode())
    atomic_write_bytes(out / "config.json", json.dumps(cfg.to_dict(), indent=1).encode())

    venv = _build_env(cfg, spec, scene)
    Algo = _algo(cfg.algo)
    ck = load_checkpoint(out / CHECKPOINT) if resume else None
    if ck is None:
        model = Algo(spec.policy, venv, seed=cfg.seed, device="cpu", verbose=0,
                     **spec.kwargs)
        clock = Clock()
    else:
        # custom_objects: schedules are rebuilt from the YAML, not unpickled.
        sched = {k: v for k, v in spec.kwargs.items()
                 if k in ("learning_rate", "clip_range", "clip_range_vf")}
        model = Algo.load(io.BytesIO(ck["model"]), env=venv, device="cpu",
                          force_reset=False, custom_objects=sched or None)
        set_env_state(venv, ck["env"])
        _set_rng_state(ck["rng"])
        if "replay_buffer" in ck:
            model.replay_buffer = pickle.loads(ck["replay_buffer"])
        clock = Clock(ck["elapsed"])
    model.set_logger(_logger(out, ck["step"] if ck else None))

    def save_best() -> None:
        vn = model.get_vec_normalize_env()
        _export(model, vn, out / "best" / "model.zip", cfg.algo)
        best_step.update(step=int(model.num_timesteps), seconds=clock.elapsed())
        atomic_write_bytes(out / "best" / "step.json", json.dumps(best_step).encode())

    best_step: dict[str, Any] = {}
    bar = ProgressBar(cfg.progress)
    evaluator = ScoreEval(scene, refs, freq=cfg.eval_freq, seeds=seeds,
                          target=cfg.target_score, csv_path=out / "eval.csv", clock=clock,
                          bar=bar, val_seeds=VALIDATION_SEEDS, save_best=save_best)
    named: dict[str, Any] = {"eval": evaluator}
    ckpt = Checkpointer(lambda: _write_checkpoint(out, model, cfg, named, clock),
                        cfg.checkpoint_freq)
    named["checkpoint"] = ckpt
    if ck is not None:
        for k, cb in named.items():
            cb.load_state_dict(ck["callbacks"][k])

    total = spec.n_timesteps
    remaining = total - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=[evaluator, ckpt, bar], reset_num_timesteps=ck is None,
                    log_interval=1, progress_bar=False)
    train_seconds = clock.elapsed()
    if not evaluator.history or evaluator.history[-1]["step"] != model.num_timesteps:
        evaluator.evaluate()
    _write_checkpoint(out, model, cfg, named, clock)

    _export(model, model.get_vec_normalize_env(), out / "final" / "model.zip", cfg.algo)
    s = evaluate(live_policy(model), scene, seeds=seeds, name=cfg.algo)
    best: dict[str, Any] | None = None
    if (out / "best" / "model.zip").exists():
        b = evaluate(load_policy(out / "best" / "model.zip"), scene, seeds=seeds,
                     name=f"{cfg.algo}-best")
        best = {**b.as_dict(), "score": normalised(b.cost_rate, refs),
                **json.loads((out / "best" / "step.json").read_text())}
    summary = {
        "config": cfg.to_dict(), "steps": int(model.num_timesteps),
        "train_seconds": train_seconds,
        "final": {**s.as_dict(), "score": normalised(s.cost_rate, refs)},
        "best_on_validation": best,
        "references": refs,
        "score_vs": {k: refs[k]["cost_rate"] for k in ("passive", "proprioceptive", "lqr",
                                                        "mpc")},
        "target_score": cfg.target_score, "reached_target": evaluator.reached,
        "best_eval": max(evaluator.history, key=lambda r: r["score"]),
    }
    atomic_write_bytes(out / "summary.json",
                       json.dumps(summary, indent=1, default=float).encode())
    venv.close()
    return summary


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m eelenv.training.train", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algo", choices=("ppo", "sac"))
    ap.add_argument("--scene", help="a scene of eelenv.tasks.SCENES (default, forward)")
    ap.add_argument("--scene-kwargs", type=json.loads,
                    help='scene overrides as JSON, e.g. \'{"flow_amplitude": 0.05}\'')
    ap.add_argument("--seed", type=int)
    ap.add_argument("--timesteps", type=lambda s: int(float(s)),
                    help="total env steps (default: the YAML's n_timesteps)")
    ap.add_argument("--n-envs", type=int)
    ap.add_argument("--out", required=True, help="run folder")
    ap.add_argument("--hyperparams", help="RL-Zoo-format YAML (default training/hyperparams)")
    ap.add_argument("--eval-freq", type=lambda s: int(float(s)))
    ap.add_argument("--eval-episodes", type=int)
    ap.add_argument("--target-score", type=float)
    ap.add_argument("--checkpoint-freq", type=lambda s: int(float(s)))
    ap.add_argument("--keep-checkpoints", action="store_true", default=None)
    ap.add_argument("--threads", type=int)
    ap.add_argument("--no-progress", dest="progress", action="store_false", default=None)
    ap.add_argument("--resume", action="store_true",
                    help="continue the run in --out from its last checkpoint")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    args = vars(_parser().parse_args(argv))
    resume = args.pop("resume")
    given = {k: v for k, v in args.items() if v is not None}
    saved = Path(given["out"]) / "config.json"
    base = TrainConfig.from_json(saved).to_dict() if resume and saved.exists() else {}
    cfg = TrainConfig.from_dict({**base, **given})
    t0 = time.perf_counter()
    summary = train(cfg, resume=resume)
    f = summary["final"]
    print(f"{cfg.algo} {cfg.scene} seed {cfg.seed}: {summary['steps']} steps, "
          f"{summary['train_seconds']:.0f} s; held-out cost {f['cost_rate']:.3f}, survival "
          f"{f['survival']:.2f}, score {f['score']:.3f} (expert 1, passive 0); reached "
          f"{cfg.target_score:g}: {summary['reached_target']}; "
          f"wall {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
