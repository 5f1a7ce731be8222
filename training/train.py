"""Train PPO, SAC, TD3, TQC or RecurrentPPO on the native batched env (one command per run).

    python -m eelenv.training.train --algo ppo --scene default --seed 0 --timesteps 5e6 \\
        --out runs/ppo-default-0
    python -m eelenv.training.train --out runs/ppo-default-0 --resume   # after a kill
    python -m eelenv.training.train --algo td3 --scene GardenEelForward-v0 --out runs/td3-f-0

``--scene`` takes a scene name or a ladder id; the hyperparameters are the YAML
entry of that rung's id (else of ``GardenEel-v1``). TD3 is stable-baselines3's,
TQC and RecurrentPPO sb3-contrib's (:mod:`eelenv.training.algos`).

The run folder holds ``config.json`` (the :class:`~eelenv.training.config.TrainConfig`),
``checkpoint.npz`` (written atomically at rollout boundaries; the one before it is
kept as ``checkpoint.prev.npz``), ``progress.csv`` and TensorBoard events (if
tensorboard is installed) from SB3's logger, ``eval.csv`` (expert-normalised score
on held-out seeds over training), ``references.json`` (the baselines' costs on
those seeds), ``final/model.zip`` with its sidecar ``model.sidecar.npz`` and
``summary.json``. A run holds a lock on its folder (``.lock``): a second process
on the same folder is refused.

A checkpoint (:mod:`eelenv.training.checkpoint`) is one ``.npz`` of plain arrays and
JSON with the SHA-256 of the whole file; no part of it is a pickle, so a checkpoint
from elsewhere cannot run code on ``--resume``, and a damaged or wrong one is refused
naming the file or the entry (``--resume`` then falls back to the previous one).

``--resume`` continues from the newest good checkpoint and reaches the same final
model as an uninterrupted run (same machine, one thread): nothing is redone or lost.
"""

from __future__ import annotations

import argparse
import csv
import inspect
import json
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eelenv.io import Busy
from eelenv.validation import FieldError, int_arg

from .checkpoint import (
    CHECKPOINT,
    PREVIOUS,
    RESUMABLE,
    CheckpointError,
    checkpoint_candidates,
    env_state,
    latest_checkpoint,
    load_checkpoint,
    restored_rollout,
    set_env_state,
    set_replay,
    set_rng_state,
    write_checkpoint,
)
from .config import MAX_TIMESTEPS, TrainConfig

__all__ = ["CHECKPOINT", "PREVIOUS", "build_parser", "env_state", "load_checkpoint", "main",
           "lock_run", "set_env_state", "train"]

def _restore_model(ck: dict[str, Any], Algo: Any, venv: Any, spec: Any, algo: str) -> Any:
    """The SB3 model of checkpoint ``ck`` on ``venv``, without unpickling: the
    pickled entries of SB3's zip are given from this run (spaces, the YAML's
    schedules and classes) and from the checkpoint's arrays (rollout state)."""
    from .algos import load_model

    defaults = {k: p.default for k, p in inspect.signature(Algo.__init__).parameters.items()}
    replace: dict[str, Any] = {"observation_space": venv.observation_space,
                               "action_space": venv.action_space, **restored_rollout(ck)}
    for key in ("learning_rate", "clip_range", "clip_range_vf", "train_freq",
                "target_entropy"):
        if key in defaults:
            replace[key] = spec.kwargs.get(key, defaults[key])
    if "action_noise" in defaults:
        replace["action_noise"] = _action_noise(spec, venv)
    replace["lr_schedule"] = replace["learning_rate"]  # rebuilt by SB3's _setup_model
    if spec.kwargs.get("policy_kwargs") is not None:
        replace["policy_kwargs"] = dict(spec.kwargs["policy_kwargs"])
    return load_model(ck["model"], algo, env=venv, device="cpu", replace=replace,
                      label=f"{ck['path']} (model)", force_reset=False)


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
    from .algos import algo_class

    return algo_class(name)


def _action_noise(spec: Any, venv: Any) -> Any:
    """The YAML's ``noise_type``/``noise_std`` as SB3's NormalActionNoise (or None)."""
    if spec.action_noise is None:
        return None
    from stable_baselines3.common.noise import NormalActionNoise

    n = int(np.prod(venv.action_space.shape))
    return NormalActionNoise(np.zeros(n), spec.action_noise["std"] * np.ones(n))


def _set_lstm_states(model: Any, arrays: dict[str, np.ndarray], path: Path) -> None:
    """Restore RecurrentPPO's last LSTM states from a checkpoint's arrays."""
    import torch
    from sb3_contrib.common.recurrent.type_aliases import RNNStates

    old = model._last_lstm_states
    parts = []
    for part, pair in zip(("pi", "vf"), old):
        got = []
        for i, t in enumerate(pair):
            a = arrays.get(f"model/_last_lstm_states.{part}.{i}")
            if a is None or a.shape != tuple(t.shape):
                raise CheckpointError(f"{path}: LSTM state {part}.{i} missing or of shape "
                                 f"{None if a is None else a.shape}, expected {tuple(t.shape)}")
            got.append(torch.as_tensor(a.copy(), dtype=t.dtype))
        parts.append(tuple(got))
    model._last_lstm_states = RNNStates(*parts)


def _resolve(cfg: TrainConfig, resume: bool) -> TrainConfig:
    out = Path(cfg.out)
    saved = out / "config.json"
    if resume:
        if not checkpoint_candidates(out):
            raise CheckpointError(f"--resume: no checkpoint ({CHECKPOINT}) in {out}")
        if not saved.exists():
            raise CheckpointError(f"--resume: no config.json in {out}")
        old = TrainConfig.from_json(saved)
        bad = [k for k, v in cfg.to_dict().items()
               if k not in RESUMABLE and k != "out" and v != getattr(old, k)]
        if bad:
            raise CheckpointError(f"--resume: config differs from {saved} in {bad}")
        return cfg
    if checkpoint_candidates(out):
        raise CheckpointError(f"{out} already holds a run; pass --resume to continue it "
                         f"or choose another --out")
    return cfg


def prepare(cfg: TrainConfig, resume: bool = False) -> tuple[TrainConfig, Any, Any]:
    """Check a run before it starts: (config, parsed hyperparameters, scene).

    Raises ``ValueError`` naming the field for a bad scene name or scene keyword,
    bad hyperparameters, a folder that already holds a run (without ``resume``) or
    none to resume, or a resumed config that differs from the saved one.
    """
    from eelenv.tasks import scene_of

    cfg = _resolve(cfg, resume)
    spec = cfg.spec()
    scene = scene_of(cfg.scene, **(cfg.scene_kwargs or {}))
    return cfg, spec, scene


def lock_run(out: Path) -> int:
    """Lock run folder ``out`` (its ``.lock``) for this process; returns the file
    descriptor, which holds the lock until closed. A ValueError if another run holds
    it."""
    from eelenv.io import open_locked

    return open_locked(out / ".lock", f"{out} is in use by another training run (it holds "
                                      f"{out / '.lock'}); wait for it or stop it first")


def train(cfg: TrainConfig, *, resume: bool = False) -> dict[str, Any]:
    """Run (or resume) one training run; returns the summary (also ``summary.json``).

    The run folder is locked for the whole run: a second ``train`` on it (another
    ``--resume``, say) raises ``ValueError`` instead of interleaving the logs. Bad
    hyperparameters (:func:`~eelenv.training.config.parse_zoo`) are a ``ValueError``
    naming the key before the folder is created.
    """
    out = Path(cfg.out)
    cfg.spec()  # the hyperparameters are checked before the folder (and its lock) is made
    lock = lock_run(out)
    try:
        return _train(cfg, resume)
    finally:
        os.close(lock)


def _train(cfg: TrainConfig, resume: bool) -> dict[str, Any]:
    import torch

    from eelenv.baselines.scoring import DEFAULT_SEEDS
    from eelenv.io import atomic_write_bytes

    from .callbacks import (
        VALIDATION_SEEDS,
        Checkpointer,
        ProgressBar,
        ScoreEval,
    )

    torch.set_num_threads(cfg.threads)
    cfg, spec, scene = prepare(cfg, resume)
    out = Path(cfg.out)
    venv = _build_env(cfg, spec, scene)
    try:
        ck = latest_checkpoint(out, venv) if resume else None
    except ValueError:
        venv.close()
        raise
    seeds = DEFAULT_SEEDS[:cfg.eval_episodes] if cfg.eval_episodes <= len(DEFAULT_SEEDS) \
        else tuple(range(DEFAULT_SEEDS[0], DEFAULT_SEEDS[0] + cfg.eval_episodes))
    refs = _run_references(out, scene, seeds, resumed=ck is not None)
    atomic_write_bytes(out / "config.json", json.dumps(cfg.to_dict(), indent=1).encode())

    model, clock = _model(cfg, spec, venv, ck)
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
    ckpt = Checkpointer(lambda: write_checkpoint(out, model, cfg, named, clock),
                        cfg.checkpoint_freq)
    named["checkpoint"] = ckpt
    if ck is not None:
        for k, cb in named.items():
            cb.load_state_dict(ck["state"]["callbacks"][k])

    total = spec.n_timesteps
    remaining = total - model.num_timesteps
    if remaining > 0:
        model.learn(remaining, callback=[evaluator, ckpt, bar], reset_num_timesteps=ck is None,
                    log_interval=1, progress_bar=False)
    train_seconds = clock.elapsed()
    if not evaluator.history or evaluator.history[-1]["step"] != model.num_timesteps:
        evaluator.evaluate()
    write_checkpoint(out, model, cfg, named, clock)

    summary = _finish(model, cfg, spec, scene, seeds, refs, evaluator, train_seconds)
    venv.close()
    return summary


def _run_references(out: Path, scene: Any, seeds: tuple[int, ...], *, resumed: bool
                    ) -> dict[str, Any]:
    """The run's reference scores (references.json): reused only by a resumed run, whose
    config (scene, seeds) was checked equal; a new run in a folder left by a run killed
    before its first checkpoint recomputes them."""
    from eelenv.io import atomic_write_bytes

    from .callbacks import run_references

    ref_path = out / "references.json"
    refs = json.loads(ref_path.read_text()) if resumed and ref_path.exists() else None
    if refs is not None and "expert" not in refs:
        raise CheckpointError(f"{out}: this run was scored against MPC (before the score was the "
                         f"task's expert's); its evaluation history cannot be continued in "
                         f"the new score: start it again in a new folder")
    if refs is None:
        refs = run_references(scene, seeds)
        atomic_write_bytes(ref_path, json.dumps(refs, indent=1).encode())
    return refs


def _model(cfg: TrainConfig, spec: Any, venv: Any, ck: dict[str, Any] | None
           ) -> tuple[Any, Any]:
    """The SB3 model and the run's clock: new, or restored from the checkpoint ``ck``
    (weights, the env's and the replay buffer's state, LSTM states, RNG, elapsed time)."""
    from .callbacks import Clock

    Algo = _algo(cfg.algo)
    if ck is None:
        noise = {"action_noise": _action_noise(spec, venv)} if spec.action_noise else {}
        model = Algo(spec.policy, venv, seed=cfg.seed, device="cpu", verbose=0,
                     **spec.kwargs, **noise)
        clock = Clock()
    else:
        model = _restore_model(ck, Algo, venv, spec, cfg.algo)
        set_env_state(venv, {k: v for k, v in ck["arrays"].items()
                             if k.startswith(("env/", "vecmonitor/", "vecnormalize/"))})
        if getattr(model, "replay_buffer", None) is not None:
            set_replay(model, ck["arrays"], ck["path"])
        if getattr(model, "_last_lstm_states", None) is not None:
            _set_lstm_states(model, ck["arrays"], ck["path"])
        try:
            set_rng_state(ck["state"]["rng"])
        except (KeyError, TypeError, ValueError, RuntimeError) as e:
            raise CheckpointError(f"{ck['path']}: its RNG state does not read back ({e!r})"
                             ) from None
        clock = Clock(ck["state"]["elapsed"])
    return model, clock


def _finish(model: Any, cfg: TrainConfig, spec: Any, scene: Any, seeds: tuple[int, ...],
            refs: dict[str, Any], evaluator: Any, train_seconds: float) -> dict[str, Any]:
    """Export the final policy, score it and the best on validation on ``seeds``, and
    write summary.json; returns the summary."""
    from eelenv.baselines.scoring import evaluate
    from eelenv.io import atomic_write_bytes

    from .algos import load_policy
    from .callbacks import live_policy, normalised

    out = Path(cfg.out)
    _export(model, model.get_vec_normalize_env(), out / "final" / "model.zip", cfg.algo)
    s = evaluate(live_policy(model), scene, seeds=seeds, name=cfg.algo, normalise_score=False)
    best: dict[str, Any] | None = None
    if (out / "best" / "model.zip").exists():
        b = evaluate(load_policy(out / "best" / "model.zip"), scene, seeds=seeds,
                     name=f"{cfg.algo}-best", normalise_score=False)
        best = {**b.as_dict(), "score": normalised(b.cost_rate, refs),
                **json.loads((out / "best" / "step.json").read_text())}
    summary = {
        "config": cfg.to_dict(), "hyperparams_key": spec.key,
        "steps": int(model.num_timesteps),
        "train_seconds": train_seconds,
        "final": {**s.as_dict(), "score": normalised(s.cost_rate, refs)},
        "best_on_validation": best,
        "references": refs,
        "score_vs": {k: refs[k]["cost_rate"] for k in ("passive", "proprioceptive", "lqr",
                                                        "mpc", "expert")},
        "target_score": cfg.target_score, "reached_target": evaluator.reached,
        "best_eval": max(evaluator.history, key=lambda r: r["score"]),
    }
    atomic_write_bytes(out / "summary.json",
                       json.dumps(summary, indent=1, default=float).encode())
    return summary


_DESCRIPTION = """\
Train PPO, SAC, TD3, TQC or RecurrentPPO on the native batched env (one command
per run); --scene takes a scene name or a ladder id (GardenEelForward-v0, ...).

The run folder (--out) gets config.json, checkpoint.npz (+ checkpoint.prev.npz),
progress.csv, eval.csv, references.json, best/ and final/model.zip, summary.json.
Flags left out take the defaults below; with --resume they take the saved run's
values instead (only --timesteps, --eval-freq, --checkpoint-freq,
--keep-checkpoints and --no-progress may differ from them)."""

_EPILOG = """\
examples:
  python -m eelenv.training.train --algo ppo --scene default --seed 0 --timesteps 5e6 \\
      --out runs/ppo-default-0
  python -m eelenv.training.train --out runs/ppo-default-0 --resume    # continue a killed run
  python -m eelenv.training.train --scene forward \\
      --scene-kwargs '{"flow_amplitude": 0.05}' --out runs/forward-calm"""


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line naming the flag (exit 2), never a traceback."""

    def error(self, message: str) -> Any:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see --help)\n")


def _json_object(text: str) -> dict[str, Any]:
    try:
        v = json.loads(text)
    except json.JSONDecodeError as e:
        raise argparse.ArgumentTypeError(f"not JSON ({e.msg}): {text!r}") from None
    if not isinstance(v, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return v


def _default(name: str) -> Any:
    from dataclasses import fields

    return next(f for f in fields(TrainConfig) if f.name == name).default


def build_parser() -> argparse.ArgumentParser:
    """The ``eelenv train`` command line."""
    ap = _Parser(prog="python -m eelenv.training.train", description=_DESCRIPTION,
                 epilog=_EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)

    def add(flag: str, field: str, what: str, shown: Any = None, **kw: Any) -> None:
        d = _default(field)
        shown = shown if shown is not None else repr(d) if isinstance(d, str) else d
        ap.add_argument(flag, dest=field, default=None, help=f"{what} (default: {shown})",
                        **kw)

    from eelenv.tasks import LADDER, SCENES

    from .algos import ALGOS

    add("--algo", "algo", "the algorithm", choices=ALGOS)
    add("--scene", "scene", f"a named scene of eelenv.tasks.SCENES: {', '.join(SCENES)}; "
        f"or a ladder id: {', '.join(r.id for r in LADDER)}", metavar="NAME")
    ap.add_argument("--scene-kwargs", dest="scene_kwargs", type=_json_object, default=None,
                    metavar="JSON", help='Scene field overrides as a JSON object, e.g. '
                    '\'{"flow_amplitude": 0.05}\' (default: none)')
    add("--seed", "seed", "seeds torch, NumPy, Python and the env copies (copy i: seed + i)",
        type=int)
    add("--timesteps", "timesteps", "total env steps, e.g. 5e6", "the YAML's n_timesteps",
        type=int_arg(lo=1, hi=MAX_TIMESTEPS), metavar="N")
    add("--n-envs", "n_envs", "copies of the batched env", "the YAML's n_envs", type=int,
        metavar="N")
    ap.add_argument("--out", required=True, metavar="DIR",
                    help="run folder (required; created if missing)")
    add("--hyperparams", "hyperparams", "an RL-Zoo-format YAML file",
        "training/hyperparams/<algo>.yml", metavar="YAML")
    add("--eval-freq", "eval_freq", "env steps between held-out evaluations (0: at the "
        "end only)", type=int_arg(lo=0), metavar="N")
    add("--eval-episodes", "eval_episodes", "held-out episodes per evaluation", type=int,
        metavar="N")
    add("--target-score", "target_score", "the expert-normalised score whose first "
        "crossing is reported", type=float, metavar="X")
    add("--checkpoint-freq", "checkpoint_freq", "env steps between checkpoints (taken at "
        "the next rollout boundary)", type=int_arg(lo=0), metavar="N")
    add("--keep-checkpoints", "keep_checkpoints", "also keep every checkpoint as "
        "checkpoints/step_<n>.npz", action="store_true")
    add("--threads", "threads", "torch threads", type=int, metavar="N")
    ap.add_argument("--no-progress", dest="progress", action="store_false", default=None,
                    help="no progress bar (default: a bar)")
    ap.add_argument("--resume", action="store_true",
                    help="continue the run in --out from its newest good checkpoint")
    return ap


#: A config field named at the start of an error message -> its flag.
def _flag_of(field: str) -> str:
    """The command-line flag of a :class:`TrainConfig` field."""
    return "--no-progress" if field == "progress" else "--" + field.replace("_", "-")


def main(argv: Sequence[str] | None = None) -> int:
    """The command line; usage errors print one line and return 2."""
    ap = build_parser()
    args = vars(ap.parse_args(argv))
    resume = args.pop("resume")
    given = {k: v for k, v in args.items() if v is not None}
    try:
        cfg = _checked_config(given, resume)
    except ValueError as e:
        ap.error(str(e))
    t0 = time.perf_counter()
    try:
        summary = train(cfg, resume=resume)
    except (Busy, CheckpointError) as e:
        print(f"{ap.prog}: error: {' '.join(str(e).split())}", file=sys.stderr)
        return 1
    f = summary["final"]
    print(f"{cfg.algo} {cfg.scene} seed {cfg.seed}: {summary['steps']} steps, "
          f"{summary['train_seconds']:.0f} s; held-out cost {f['cost_rate']:.3f}, survival "
          f"{f['survival']:.2f}, score {f['score']:.3f} (expert 1, passive 0); reached "
          f"{cfg.target_score:g}: {summary['reached_target']}; "
          f"wall {time.perf_counter() - t0:.0f} s")
    return 0


def _checked_config(given: dict[str, Any], resume: bool) -> TrainConfig:
    """The run's config from the given flags (and, with ``resume``, the saved config),
    checked as :func:`prepare` checks it; ``ValueError`` messages start with the flag
    to blame."""
    from eelenv.tasks import scene_of

    saved = Path(given["out"]) / "config.json"
    base: dict[str, Any] = {}
    if resume and saved.exists():
        try:
            base = TrainConfig.from_json(saved).to_dict()
        except (ValueError, TypeError) as e:
            raise ValueError(f"--resume: {saved} is not a readable run config ({e})") from None
    try:
        cfg = TrainConfig.from_dict({**base, **given})
    except FieldError as e:
        raise ValueError(f"{_flag_of(e.field)}: {e}") from None
    _resolve(cfg, resume)  # its messages name --resume or the folder
    try:
        cfg.spec()
    except (ValueError, OSError) as e:
        raise ValueError(f"--hyperparams: {e}") from None
    try:  # the name alone first: its error is --scene's, an override's --scene-kwargs'
        scene_of(cfg.scene)
    except ValueError as e:
        raise ValueError(f"--scene: {e}") from None
    try:
        scene_of(cfg.scene, **(cfg.scene_kwargs or {}))
    except ValueError as e:
        raise ValueError(f"--scene-kwargs: {e}") from None
    return cfg


if __name__ == "__main__":
    raise SystemExit(main())
