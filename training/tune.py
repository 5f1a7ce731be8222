"""Hyperparameter search with Optuna; the study lives in a database.

    python -m eelenv.training.tune --algo ppo --task default --trials 20 --timesteps 2e5 \\
        --out runs/tune-ppo-default
    python -m eelenv.training.tune ... --workers 2                     # two processes, one study
    python -m eelenv.training.tune ... --storage postgresql://host/db  # trials over machines
    python -m eelenv.training.tune ... --scheduler tcp://host:8786     # workers on a Dask cluster

Every trial samples hyperparameters (an RL-Zoo-style sampler below), writes them as
an RL Zoo YAML ``<out>/trial-<n>/hyperparams.yml`` and trains one run with
:func:`eelenv.training.train.train` into ``<out>/trial-<n>/``; its value is the
best cost rate on the *validation* seeds (``VALIDATION_SEEDS``: the held-out seeds
only report), to be minimised. The study is stored in ``--storage`` (default: the
SQLite file ``<out>/optuna.db``; any Optuna storage URL, e.g. PostgreSQL or MySQL,
spreads trials over machines). Workers send a heartbeat: a worker killed mid-trial
leaves its trial RUNNING only until another worker notices the missing heartbeat,
which marks it FAIL and enqueues it again (``RetryHeartbeatStaleTrialCallback``), so no
trial is lost. Re-running the same command continues the study (``load_if_exists``)
up to ``--trials`` finished trials. The worker processes of ``--workers N`` end when
the command does, even by ``kill -9``.

With ``--scheduler ADDRESS`` each worker is a task on that Dask cluster (``--workers``
of them, by default one per slot of the cluster), as ``ladder_runs`` and the sweeps
run theirs; a task whose Dask worker dies is run again by the scheduler, and its
trial is retried through the heartbeat as above. The workers must reach the study's
storage and ``--out``: the default SQLite file suits a ``LocalCluster`` or a shared
filesystem without locking problems; a real cluster wants a database URL. Tasks on a
cluster are the cluster's: a killed ``tune`` leaves them running to their end (the
study stays consistent; rerunning the command continues it).
"""

from __future__ import annotations

import argparse
import functools
import math
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from eelenv.policies import ALGOS  # the algorithms with a sampler: every one
from eelenv.validation import check_out_dir, int_arg
from eelenv.workers import die_with_parent

from .config import MAX_TIMESTEPS

__all__ = ["ALGOS", "build_parser", "main", "objective", "sample_hyperparams", "study_storage",
           "summary"]

#: Seconds between a worker's heartbeats, and how long a missing one is tolerated.
HEARTBEAT = 10
GRACE = 60


def _ppo_family(trial: Any, n_envs: Sequence[int], extra_pk: str = "") -> dict[str, Any]:
    """PPO's space (RecurrentPPO's too: the same on-policy update, an LSTM extra)."""
    log_std = trial.suggest_float("log_std_init", -5.0, 0.0)
    n_steps = trial.suggest_categorical("n_steps", [16, 32, 64, 128, 256])
    envs = trial.suggest_categorical("n_envs", list(n_envs))
    batch = trial.suggest_categorical("batch_size", [64, 256, 1024])
    actor = trial.suggest_categorical("actor", ["linear", "64x64"])
    pi = "[]" if actor == "linear" else "[64, 64]"
    return {
        "n_envs": envs, "normalize": "dict(norm_obs=True, norm_reward=True)",
        "n_steps": n_steps, "batch_size": min(batch, n_steps * envs),
        "n_epochs": trial.suggest_categorical("n_epochs", [5, 10, 20]),
        "gamma": trial.suggest_categorical("gamma", [0.98, 0.99, 0.995]),
        "gae_lambda": trial.suggest_categorical("gae_lambda", [0.9, 0.95, 0.98]),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 3e-3, log=True),
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
        "ent_coef": trial.suggest_float("ent_coef", 1e-8, 1e-2, log=True),
        "vf_coef": 0.5, "max_grad_norm": 0.5,
        "policy_kwargs": (f"dict(log_std_init={log_std:.4f}, "
                          f"ortho_init=True, activation_fn=nn.Tanh, "
                          f"net_arch=dict(pi={pi}, vf=[64, 64]){extra_pk})"),
    }


def _off_policy(trial: Any) -> dict[str, Any]:
    """The replay-buffer entries SAC, TQC and TD3 share (sac.yml's keys)."""
    return {
        "n_envs": trial.suggest_categorical("n_envs", [4, 16]),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 3e-3, log=True),
        "buffer_size": 1_000_000,
        "batch_size": trial.suggest_categorical("batch_size", [64, 256, 1024]),
        "learning_starts": trial.suggest_categorical("learning_starts", [100, 1000, 10000]),
        "gamma": trial.suggest_categorical("gamma", [0.98, 0.99, 0.995]),
        "tau": trial.suggest_categorical("tau", [0.005, 0.02]),
        "train_freq": 1,
        "gradient_steps": trial.suggest_categorical("gradient_steps", [1, 2, 4]),
    }


def sample_hyperparams(trial: Any, algo: str) -> dict[str, Any]:
    """An RL Zoo entry for ``algo`` (one of :data:`ALGOS`) with values drawn by ``trial``.

    PPO and RecurrentPPO share one space (RecurrentPPO adds the LSTM's hidden size);
    SAC, TQC and TD3 share the replay-buffer entries, TQC adds its critic's quantiles
    to SAC's, TD3 replaces the entropy by Gaussian action noise (its scale drawn small:
    an exploration step above ~0.03 loses the unstable posture, ppo.yml) and its
    target-smoothing noise.
    """
    if algo == "ppo":
        return {**_ppo_family(trial, [16, 64]), "policy": "MlpPolicy"}
    if algo == "recurrentppo":
        hidden = trial.suggest_categorical("lstm_hidden_size", [16, 32, 64])
        return {**_ppo_family(trial, [16, 64], f", lstm_hidden_size={hidden}"),
                "policy": "MlpLstmPolicy"}
    if algo in ("sac", "tqc"):
        log_std = trial.suggest_float("log_std_init", -4.0, 0.0)
        arch = trial.suggest_categorical("net_arch", ["[64, 64]", "[256, 256]"])
        entry = {**_off_policy(trial), "policy": "MlpPolicy",
                 "normalize": "dict(norm_obs=True, norm_reward=False)", "ent_coef": "auto"}
        pk = f"log_std_init={log_std:.4f}, net_arch={arch}"
        if algo == "tqc":
            q = trial.suggest_categorical("n_quantiles", [10, 25, 50])
            entry["top_quantiles_to_drop_per_net"] = trial.suggest_categorical(
                "top_quantiles_to_drop_per_net", [0, 2, 5])
            pk += f", n_quantiles={q}, n_critics=2"
        return {**entry, "policy_kwargs": f"dict({pk})"}
    if algo == "td3":
        arch = trial.suggest_categorical("net_arch", ["[64, 64]", "[256, 256]"])
        return {**_off_policy(trial), "policy": "MlpPolicy",
                "normalize": "dict(norm_obs=True, norm_reward=True)",
                "noise_type": "normal",
                "noise_std": trial.suggest_float("noise_std", 1e-3, 0.1, log=True),
                "policy_delay": trial.suggest_categorical("policy_delay", [1, 2]),
                "target_policy_noise": trial.suggest_categorical("target_policy_noise",
                                                                 [0.05, 0.1, 0.2]),
                "target_noise_clip": 0.5,
                "policy_kwargs": f"dict(net_arch={arch})"}
    raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")


def _write_yaml(path: Path, env_id: str, entry: dict[str, Any], timesteps: int) -> None:
    import yaml

    from eelenv.io import atomic_write_bytes

    doc = {env_id: {**entry, "n_timesteps": float(timesteps)}}
    atomic_write_bytes(path, yaml.safe_dump(doc, sort_keys=False).encode())


def objective(trial: Any, args: argparse.Namespace) -> float:
    """Train one run with the trial's hyperparameters; its best validation cost rate."""
    import csv

    from eelenv.tasks import rung_of
    from eelenv.training.config import TrainConfig
    from eelenv.training.train import train

    out = Path(args.out) / f"trial-{trial.number}"
    out.mkdir(parents=True, exist_ok=True)
    yml = out / "hyperparams.yml"
    # keyed by the rung's id: the entry drops into training/hyperparams/<algo>.yml as is
    _write_yaml(yml, rung_of(args.task).id, sample_hyperparams(trial, args.algo),
                args.timesteps)
    cfg = TrainConfig(algo=args.algo, scene=args.task, seed=args.seed, timesteps=args.timesteps,
                      out=str(out / "run"), hyperparams=str(yml), eval_freq=args.eval_freq,
                      eval_episodes=args.eval_episodes, checkpoint_freq=args.timesteps,
                      progress=False)
    summary = train(cfg)
    with open(out / "run" / "eval.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    vals = [float(r["val_cost_rate"]) for r in rows if r.get("val_cost_rate")]
    if not vals or not all(map(math.isfinite, vals)):
        raise RuntimeError(f"trial {trial.number}: no finite validation cost in {out}")
    best = min(vals)
    trial.set_user_attr("final_score", summary["final"]["score"])
    trial.set_user_attr("run", str(out / "run"))
    return best


def study_storage(url: str, heartbeat: int = HEARTBEAT, grace: int = GRACE) -> Any:
    """The study's storage with worker heartbeats and retry of failed trials."""
    import warnings

    from optuna.exceptions import ExperimentalWarning
    from optuna.storages import RDBStorage, RetryHeartbeatStaleTrialCallback

    # SQLite: wait for the other worker's write lock instead of failing at once.
    engine = {"connect_args": {"timeout": 60}} if url.startswith("sqlite") else None
    with warnings.catch_warnings():  # heartbeats and the retry are used on purpose
        warnings.simplefilter("ignore", ExperimentalWarning)
        return RDBStorage(url, heartbeat_interval=heartbeat, grace_period=grace,
                          heartbeat_stale_trial_callback=RetryHeartbeatStaleTrialCallback(
                              max_retry=3),
                          engine_kwargs=engine)


def _open_storage(ap: argparse.ArgumentParser, args: argparse.Namespace) -> Any:
    """The study's storage, opened (and its tables made) before any trial; a URL that
    does not parse, names an unknown database or a driver that is not installed, or
    cannot be opened is one line naming ``--storage`` (exit status 2)."""
    from sqlalchemy.exc import SQLAlchemyError

    try:
        return study_storage(args.storage, args.heartbeat, args.grace)
    except (ImportError, ValueError, SQLAlchemyError) as exc:
        why = " ".join(str(exc).split("\n")[0].split())  # SQLAlchemy adds a help link below
        cause = exc.__cause__
        if isinstance(exc, ImportError) and cause is not None:
            why += f" ({cause})"  # optuna's message does not name the missing module
        ap.exit(2, f"{ap.prog}: error: --storage {args.storage!r}: cannot open the study's "
                   f"storage: {why}\n")


def _worker(args: argparse.Namespace, storage: Any) -> int:
    import optuna

    study = optuna.create_study(study_name=args.study, storage=storage, direction="minimize",
                                sampler=optuna.samplers.TPESampler(seed=args.seed),
                                load_if_exists=True)
    from optuna.trial import TrialState

    # Stop once the study (all workers together) has --trials finished trials.
    study.optimize(lambda t: objective(t, args), n_trials=None,
                   callbacks=[optuna.study.MaxTrialsCallback(
                       args.trials, states=(TrialState.COMPLETE, TrialState.PRUNED))],
                   catch=(RuntimeError,))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``eelenv tune`` command line."""
    ap = argparse.ArgumentParser(prog="python -m eelenv.training.tune",
                                 description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="\n\n".join(__doc__.split("\n\n")[1:3]))
    ap.add_argument("--algo", choices=ALGOS, default="ppo",
                    help="the algorithm (default: %(default)s)")
    ap.add_argument("--task", default="default",
                    help="a ladder rung, by id or preset name (default: %(default)s)")
    ap.add_argument("--trials", type=int, default=20,
                    help="finished trials the study should reach (default: %(default)s)")
    ap.add_argument("--timesteps", type=int_arg(lo=1, hi=MAX_TIMESTEPS), default=200_000,
                    help="env steps per trial, a whole number such as 2e5 "
                         "(default: %(default)g)")
    ap.add_argument("--eval-freq", type=int_arg(lo=1), default=50_000,
                    help="env steps between evaluations (default: %(default)g)")
    ap.add_argument("--eval-episodes", type=int_arg(lo=2), default=8,
                    help="held-out episodes per evaluation, reported only (default: "
                         "%(default)s)")
    ap.add_argument("--seed", type=int_arg(lo=0, hi=2**32 - 1), default=0,
                    help="the runs' seed and the sampler's, below 2**32 (default: "
                         "%(default)s)")
    ap.add_argument("--out", required=True, help="folder of the trials' runs (required)")
    ap.add_argument("--storage", default=None,
                    help="Optuna storage URL (default: sqlite:///<out>/optuna.db)")
    ap.add_argument("--study", default=None,
                    help="study name (default: <algo>-<task>)")
    ap.add_argument("--workers", type=int, default=None,
                    help="worker processes sharing the study (default: 1; with "
                         "--scheduler, one per slot of the cluster)")
    ap.add_argument("--scheduler", default=None, metavar="ADDRESS",
                    help="a Dask scheduler: run each worker as a task on that cluster")
    ap.add_argument("--heartbeat", type=int, default=HEARTBEAT,
                    help="seconds between a worker's heartbeats (default: %(default)s)")
    ap.add_argument("--grace", type=int, default=GRACE,
                    help="seconds without a heartbeat before a running trial is marked "
                         "failed and retried (default: %(default)s)")
    ap.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    from eelenv.tasks import rung_of

    try:
        rung_of(args.task)
    except ValueError as exc:
        ap.error(f"--task: {exc}")
    for flag in ("trials", "workers", "heartbeat", "grace"):
        if getattr(args, flag) is not None and getattr(args, flag) < 1:
            ap.error(f"--{flag.replace('_', '-')} must be at least 1")
    if args.grace <= args.heartbeat:
        ap.error("--grace must exceed --heartbeat")
    if args.scheduler is not None:
        import importlib.util

        if importlib.util.find_spec("distributed") is None:
            ap.exit(2, f"{ap.prog}: error: --scheduler needs dask[distributed]: pip install "
                       "'eelenv[sweeps]'\n")
    try:
        check_out_dir(args.out, "--out")
    except ValueError as exc:
        ap.exit(2, f"{ap.prog}: error: {exc}\n")
    args.storage = args.storage or f"sqlite:///{Path(args.out).resolve() / 'optuna.db'}"
    args.study = args.study or f"{args.algo}-{args.task}"
    storage = _open_storage(ap, args)
    if args.worker:
        return _worker(args, storage)
    if args.scheduler is None and (args.workers or 1) == 1:
        rc = _worker(args, storage)
        print(report(summary(storage, args.study), args.out))
        return rc
    argv = list(argv if argv is not None else sys.argv[1:])
    # absolute: a Dask worker runs in a folder of its own (the last --out wins)
    cmd = [sys.executable, "-m", "eelenv.training.tune", *argv, "--worker",
           "--storage", args.storage, "--study", args.study,
           "--out", str(Path(args.out).resolve())]
    # Create the study once, before the workers race to it.
    import optuna

    optuna.create_study(study_name=args.study, storage=storage, direction="minimize",
                        load_if_exists=True)
    if args.scheduler is not None:
        try:
            codes = _on_cluster(args.scheduler, args.workers, cmd)
        except (OSError, TimeoutError) as exc:
            ap.exit(2, f"{ap.prog}: error: --scheduler {args.scheduler!r}: cannot reach the "
                       f"Dask scheduler ({type(exc).__name__}: {exc})\n")
    else:
        # The workers die with this process (kill -9 too), as the sweeps' workers do.
        procs = [subprocess.Popen(cmd,
                                  preexec_fn=functools.partial(die_with_parent, os.getpid()))
                 for _ in range(args.workers)]
        codes = [p.wait() for p in procs]
    print(report(summary(storage, args.study), args.out))
    # any worker that failed (a signal is negative, a lost Dask task −1) fails the command
    return next((1 if c < 0 else c for c in codes if c != 0), 0)


def worker_task(cmd: Sequence[str]) -> int:
    """One study worker, run to its end (a Dask task): its exit status. The worker
    process dies with the process running this."""
    return subprocess.run(list(cmd), check=False,
                          preexec_fn=functools.partial(die_with_parent, os.getpid())
                          ).returncode


def _on_cluster(scheduler: str, workers: int | None, cmd: Sequence[str]) -> list[int]:
    """``workers`` (default: the cluster's slots) study workers as tasks on the Dask
    cluster at ``scheduler``; their exit statuses (−1: the task itself failed)."""
    import concurrent.futures as cf

    from eelenv.workers import executor

    with executor(scheduler, None) as (ex, slots):
        futures = [ex.submit(worker_task, list(cmd)) for _ in range(workers or slots)]
        codes = []
        for fut in cf.as_completed(futures):
            try:
                codes.append(fut.result())
            except Exception as exc:  # noqa: BLE001 - the task, not the study, failed
                print(f"a study worker's task failed: {type(exc).__name__}: {exc}",
                      file=sys.stderr, flush=True)
                codes.append(-1)
    return codes


def summary(storage: str, study: str) -> dict[str, Any]:
    """The study's best trial and its trial states (for reports)."""
    import optuna

    st = optuna.load_study(study_name=study, storage=storage)
    states: dict[str, int] = {}
    for t in st.get_trials(deepcopy=False):
        states[t.state.name] = states.get(t.state.name, 0) + 1
    best = st.best_trial if any(t.state.name == "COMPLETE" for t in st.trials) else None
    return {"states": states, "best": None if best is None else
            {"number": best.number, "value": best.value, "params": best.params}}


def report(rep: dict[str, Any], out: str | Path) -> str:
    """What a finished study prints: its trials by state and the best trial, its value,
    parameters and the YAML that reproduces it."""
    states = ", ".join(f"{n} {k.lower()}" for k, n in sorted(rep["states"].items()))
    best = rep["best"]
    if best is None:
        return f"tune: no trial completed ({states or 'no trials'})"
    params = ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                       for k, v in best["params"].items())
    yml = Path(out) / f"trial-{best['number']}" / "hyperparams.yml"
    return (f"tune: {states}; best trial {best['number']}: cost rate {best['value']:.4g} "
            f"on the validation seeds\n  {params}\n  its YAML: {yml}")


if __name__ == "__main__":
    raise SystemExit(main())

