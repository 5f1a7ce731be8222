"""Minari datasets of controller rollouts on the task ladder, for offline RL and imitation.

    python -m eelenv.training.datasets --tasks ladder                # every rung × policy
    python -m eelenv.training.datasets --tasks GardenEelWeak-v0 --policies expert --episodes 8

One dataset per (rung, policy): ``eelenv/<scene>/<policy>-v0`` in Minari's dataset
folder (``MINARI_DATASETS_PATH``, or ``--root``), ``<scene>`` the rung's preset name
(:data:`eelenv.tasks.LADDER`; a rung is named by its Gymnasium id or its preset).
Episode i starts from ``reset(seed=first_seed + i)`` of the rung's own registered env,
``gym.make(rung.id)``, which is also the env the dataset records (so
``dataset.recover_environment()`` rebuilds it), and every episode replays exactly: its
recorded actions, stepped in that env from its seed, give its observations and rewards
bit for bit (:func:`replay`). The default first seed, 3 000 000, is disjoint from the
tuning, validation and held-out seeds.

Policies, each the comparison's own controller of the rung (one definition:
:func:`eelenv.baselines.compare.build_controller`, with the parameters compare tunes on
the training seeds):

* ``expert``: the rung's expert (the receding-horizon optimum on the env's model; on
  the Switch rung the transition plan's TVLQR);
* ``proprioceptive``: the law δM = g δκ at the tuned gain. It needs curvature sensors
  and a hold base, so it does not apply on the Sparse and Reach rungs: those datasets
  are skipped with the reason printed and counted, never a silent gap.

A dataset is read as data only (:func:`load`, the one reader; ``main``, :func:`replay`
and the behaviour cloning go through it): its ``data/metadata.json`` must record the
rung's registered env spec (id, entry points, kwargs; no wrappers) and the rung's
observation and action spaces, checked before Minari reads the file, since Minari
builds the env of a recorded spec (to rebuild a missing space, or in
``recover_environment``). A dataset that is not the rung's is a ``ValueError`` naming
the file and the entry; :func:`replay` steps ``gym.make(rung.id)`` itself.

The dataset's description holds, after the line ``provenance:``, a JSON record read
back by :func:`provenance`: the rung id, the scene's fields, the seeds, the tuned
parameters, the controller's settings, the recording's seconds and the code version
(eelenv's version, the git commit and whether the tree had uncommitted changes).

The episodes of one dataset run in lock-step: one ``gym.make(rung.id)`` per episode,
their observations stacked into one call of the (batched) controller, so that the slow
experts solve their optimal-control problems for all episodes at once. Each env still
steps alone, with exactly the action recorded.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import time
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eelenv.validation import check_int

from .dataset_checks import check_metadata

__all__ = ["FIRST_SEED", "POLICIES", "build_parser", "check_metadata", "dataset_id", "load", "main",
           "make_dataset", "provenance", "record", "replay", "rung_parameters", "rungs"]

FIRST_SEED = 3_000_000
POLICIES = ("expert", "proprioceptive")
#: Steps timed before the expected duration of a recording is printed.
PROBE_STEPS = 4


def rungs(keys: Sequence[str]) -> list[Any]:
    """The ladder rungs named by ``keys`` (ids or preset names; ``["ladder"]``: all)."""
    from eelenv.tasks import LADDER, rung_of

    keys = list(keys)
    if keys == ["ladder"]:
        return list(LADDER)
    return [rung_of(k) for k in keys]


def dataset_id(task: str, policy: str) -> str:
    """``eelenv/<scene>/<policy>-v0`` of the rung ``task`` (its id or preset name)."""
    from eelenv.tasks import rung_of

    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    return f"eelenv/{rung_of(task).scene}/{policy}-v0"


def rung_parameters(task: str) -> dict[str, Any]:
    """The parameters ``eelenv compare`` tunes for the rung ``task`` on the training
    seeds (:func:`eelenv.baselines.references.tuned_parameters`: proprioceptive gain,
    LQR shape weight, also the expert's), plus ``"not_applicable"``: for each
    controller that does not apply there (or failed to build in the tuning) the reason."""
    from eelenv.baselines.references import tuned_parameters as tune
    from eelenv.tasks import rung_of, scene_of

    tuned, rows = tune(scene_of(rung_of(task).scene), quick=False)
    return {**tuned, "not_applicable": {label: f"{s.status}: {s.note}"
                                        for label, s in rows.items()}}


def _controller(task: str, policy: str, tuned: dict[str, Any]) -> tuple[Any, dict[str, Any]]:
    """The comparison's controller ``policy`` of the rung (``build_controller``; raises
    ``NotApplicable`` where it does not apply) and its settings, for the provenance."""
    from eelenv.baselines.compare import build_controller
    from eelenv.baselines.controllers import NotApplicable
    from eelenv.tasks import rung_of, scene_of

    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    why = tuned.get("not_applicable", {}).get(policy)
    if why is not None:  # compare's tuning found it does not apply (no gain was tuned)
        raise NotApplicable(why)
    ctrl = build_controller(scene_of(rung_of(task).scene), policy, tuned)
    settings = {k: v for k, v in vars(ctrl).items()
                if isinstance(v, (int, float, str, bool)) and not k.startswith("_")}
    return ctrl, {"class": type(ctrl).__name__, "name": getattr(ctrl, "name", ""),
                  **settings}


def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(["git", *args], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parent, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() if out.returncode == 0 else None


def _code_version() -> dict[str, Any]:
    import eelenv

    status = _git("status", "--porcelain", "--untracked-files=no")
    return {"eelenv_version": eelenv.__version__, "commit": _git("rev-parse", "HEAD") or
            "unknown", "dirty": None if status is None else bool(status)}


def record(ctrl: Any, env_id: str, seeds: Sequence[int], *, progress: bool = True,
           say: Any = print, label: str = "") -> tuple[list[dict[str, Any]], float]:
    """Run ``ctrl`` on one ``gym.make(env_id)`` per seed, in lock-step.

    Every step stacks the observations of the episodes still running (a finished one
    keeps its last observation, its action unused) into one ``ctrl.predict`` call, then
    steps each env with its own row of the actions (float32, as recorded). After
    ``PROBE_STEPS + 1`` steps the expected duration is printed: the first step's time
(where a controller does its per-episode set-up) plus the median of the next
``PROBE_STEPS`` for each later step, as ``eelenv compare``'s probe.

    Returns
    -------
    episodes : list of dict
        Per seed: ``seed``, ``observations`` (T+1 rows), ``actions``, ``rewards``,
        ``terminations``, ``truncations`` (T rows each).
    seconds : float
    """
    import gymnasium as gym

    from eelenv.progress import progress as bar_of

    envs = [gym.make(env_id) for _ in seeds]
    t0 = time.perf_counter()
    try:
        first = [env.reset(seed=int(s))[0] for env, s in zip(envs, seeds)]
        eps = [{"seed": int(s), "observations": [o], "actions": [], "rewards": [],
                "terminations": [], "truncations": []} for s, o in zip(seeds, first)]
        N = len(envs)
        live = np.ones(N, dtype=bool)
        obs = np.stack(first)
        start = np.ones(N, dtype=bool)
        state = None
        horizon = envs[0].unwrapped.scene.horizon
        shape = envs[0].action_space.shape
        bar = bar_of(total=horizon, desc=f"{label or env_id}", unit="step",
                     enabled=progress, leave=False)
        step, times = 0, []
        while live.any():
            t_step = time.perf_counter()
            a, state = ctrl.predict(obs, state, episode_start=start, deterministic=True)
            start = np.zeros(N, dtype=bool)
            a = np.asarray(a, dtype=np.float32).reshape(N, *shape)
            for i in np.flatnonzero(live):
                o, r, term, trunc, _ = envs[i].step(a[i])
                e = eps[i]
                e["observations"].append(o)
                e["actions"].append(a[i])
                e["rewards"].append(float(r))
                e["terminations"].append(bool(term))
                e["truncations"].append(bool(trunc))
                obs[i] = o
                live[i] = not (term or trunc)
            step += 1
            bar.update(1)
            times.append(time.perf_counter() - t_step)
            if step == PROBE_STEPS + 1 and live.any():
                # the first step holds the per-episode set-up (e.g. Reach's static
                # optimum), the later ones the steady cost: as compare's probe
                per = float(np.median(times[1:]))
                say(f"  {label or env_id}: expected ≈ {times[0] + per * (horizon - 1):.0f} s "
                    f"for {N} episodes (first step {times[0]:.2g} s, then {per:.2g} s per "
                    f"step over the next {PROBE_STEPS}; lost episodes end sooner)",
                    flush=True)
        bar.close()
    finally:
        for env in envs:
            env.close()
    return eps, time.perf_counter() - t0


def make_dataset(task: str, policy: str, episodes: int = 32, first_seed: int = FIRST_SEED,
                 root: str | None = None, *, tuned: dict[str, Any] | None = None,
                 progress: bool = True, say: Any = print) -> Any:
    """Record ``episodes`` episodes of ``policy`` on the rung ``task`` as a Minari dataset.

    Parameters
    ----------
    task : str
        A ladder rung, by id (``"GardenEelWeak-v0"``) or preset name (``"weak"``).
    policy : {"expert", "proprioceptive"}
    episodes : int
        Episode i starts from ``reset(seed=first_seed + i)``.
    root : str, optional
        Minari's dataset folder (sets ``MINARI_DATASETS_PATH``).
    tuned : dict, optional
        The compare tuning of the rung (:func:`rung_parameters`); tuned here if None.

    Raises
    ------
    ValueError
        Unknown rung or policy, or ``episodes`` not a positive integer.
    eelenv.baselines.controllers.NotApplicable
        The policy does not apply to the rung (a ``ValueError`` too).
    """
    import gymnasium as gym
    import minari
    from minari.data_collector.episode_buffer import EpisodeBuffer

    from eelenv.tasks import rung_of, scene_of

    rung = rung_of(task)
    if policy not in POLICIES:
        raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
    episodes = check_int(episodes, "episodes", lo=1, exact=True)
    _set_root(root)
    if tuned is None:
        tuned = rung_parameters(rung.id)
    ctrl, settings = _controller(rung.id, policy, tuned)
    seeds = [first_seed + i for i in range(episodes)]
    eps, seconds = record(ctrl, rung.id, seeds, progress=progress, say=say,
                          label=f"{policy} on {rung.id}")
    buffers = [EpisodeBuffer(id=i, seed=e["seed"], observations=e["observations"],
                             actions=e["actions"], rewards=e["rewards"],
                             terminations=e["terminations"], truncations=e["truncations"],
                             infos={}) for i, e in enumerate(eps)]
    scene = scene_of(rung.scene)
    prov = {"rung": rung.id, "task": rung.scene, "policy": policy, "episodes": episodes,
            "first_seed": first_seed, "seeds": seeds,
            "scene_overrides": dict(_plain(dict(_scene_overrides(rung.scene)))),
            "scene": _plain(dict(scene.__dict__)), "tuned": _plain(tuned),
            "controller": settings, "report": _plain(_report(ctrl)),
            "record_seconds": seconds, **_code_version()}
    description = (f"{policy} rollouts on the eelenv ladder rung {rung.id} "
                   f"({rung.title}); episode i starts from reset(seed={first_seed} + i)."
                   "\nprovenance: " + json.dumps(prov, sort_keys=True))
    env = gym.make(rung.id)
    try:
        with warnings.catch_warnings():  # Minari asks for a contact e-mail; there is none
            warnings.filterwarnings("ignore", message=".*author_email", category=UserWarning)
            ds = minari.create_dataset_from_buffers(
                dataset_id=dataset_id(rung.id, policy), buffer=buffers, env=env,
                eval_env=env.spec, algorithm_name=policy, description=description,
                author="eelenv", code_permalink="eelenv.training.datasets")
    finally:
        env.close()
    return ds


def _scene_overrides(name: str) -> Any:
    from eelenv.tasks import SCENES

    return SCENES[name]


def _report(ctrl: Any) -> dict[str, Any]:
    return dict(ctrl.report()) if hasattr(ctrl, "report") else {}


def _plain(obj: Any) -> Any:
    """``obj`` as JSON values: tuples as lists, ±inf and NaN as strings."""
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else str(v)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if obj is None or isinstance(obj, (bool, int, str)):
        return obj
    return str(obj)


def _set_root(root: str | None) -> None:
    if root is not None:
        import os

        os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())


def load(task: str, policy: str, root: str | None = None) -> Any:
    """The dataset of ``policy`` on the rung ``task`` (``FileNotFoundError`` if absent).

    The one reader of the datasets here (``main``, :func:`replay` and the behaviour
    cloning read through it): the dataset's ``data/metadata.json`` is checked
    (:func:`check_metadata`) before Minari reads it, so a file cannot make Minari build
    another env (it rebuilds the env from the recorded spec when a space is missing,
    and ``recover_environment`` builds it always). ``ValueError`` naming the file and
    the entry for a dataset that is not the rung's.
    """
    import minari

    from eelenv.tasks import rung_of

    _set_root(root)
    rung = rung_of(task)
    did = dataset_id(rung.id, policy)
    if not _data_path(did).is_dir():
        raise FileNotFoundError(f"no local dataset {did!r}: make it with python -m "
                                f"eelenv.training.datasets --tasks {task} --policies {policy}")
    meta_path = _data_path(did) / "metadata.json"
    meta = check_metadata(meta_path, rung.id)
    if meta.get("dataset_id") != did:
        raise ValueError(f"{meta_path}: dataset_id {meta.get('dataset_id')!r} is not {did!r}")
    return minari.load_dataset(did)


def _data_path(did: str) -> Path:
    """The ``data`` folder of the dataset ``did`` in Minari's dataset folder."""
    from minari.storage.datasets_root_dir import get_dataset_path

    return Path(get_dataset_path(did)) / "data"


def stale_scene(task: str, prov: dict[str, Any]) -> str | None:
    """Why a dataset's recorded scene is not the rung's preset now (None: it is): a
    preset changed since (e.g. an integrator tolerance), the episodes are another task's."""
    from eelenv.tasks import rung_of, scene_of

    now = _plain(dict(scene_of(rung_of(task).scene).__dict__))
    then = prov.get("scene")
    if then == now:
        return None
    if not isinstance(then, dict):
        return "no recorded scene"
    diff = sorted(k for k in set(now) | set(then) if now.get(k) != then.get(k))
    return f"a scene that differs from the preset now in {diff}"


def provenance(dataset: Any) -> dict[str, Any]:
    """The provenance JSON recorded in a dataset's description."""
    text = dataset.storage.metadata.get("description") or ""
    marker = "\nprovenance: "
    if marker not in text:
        raise ValueError(f"dataset {dataset.spec.dataset_id!r} has no provenance record")
    return json.loads(text.split(marker, 1)[1])


def _rung_of_dataset(dataset: Any) -> Any:
    """The rung whose dataset ``dataset`` is, by its id ``eelenv/<scene>/<policy>-v0``."""
    from eelenv.tasks import rung_of

    did = str(dataset.spec.dataset_id)
    parts = did.split("/")
    if len(parts) != 3 or parts[0] != "eelenv" or parts[2] not in {f"{p}-v0" for p in POLICIES}:
        raise ValueError(f"dataset {did!r} is not one of eelenv's (eelenv/<scene>/<policy>-v0)")
    return rung_of(parts[1])


def replay(dataset: Any, episode: int) -> tuple[np.ndarray, np.ndarray]:
    """Step the rung's registered env (the one the dataset records: its metadata is
    checked first, :func:`check_metadata`) with episode ``episode``'s actions from its
    recorded seed; returns the observations and rewards it gives."""
    import gymnasium as gym

    rung = _rung_of_dataset(dataset)
    check_metadata(Path(dataset.storage.data_path) / "metadata.json", rung.id)
    ep = next(iter(dataset.iterate_episodes([episode])))
    seed = next(iter(dataset.storage.get_episode_metadata([episode])))["seed"]
    env = gym.make(rung.id)
    try:
        obs, _ = env.reset(seed=int(seed))
        observations, rewards = [obs], []
        for a in ep.actions:
            obs, r, *_ = env.step(a)
            observations.append(obs)
            rewards.append(r)
    finally:
        env.close()
    return np.array(observations), np.array(rewards)


def build_parser() -> argparse.ArgumentParser:
    """The ``eelenv datasets`` command line."""
    from eelenv.tasks import LADDER

    ap = argparse.ArgumentParser(prog="python -m eelenv.training.datasets",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=["ladder"], metavar="TASK",
                    help="ladder rungs by id or preset name, or 'ladder' (default): "
                         + ", ".join(r.id for r in LADDER))
    ap.add_argument("--policies", nargs="+", choices=POLICIES, default=list(POLICIES),
                    help="the controllers recorded (default: both)")
    ap.add_argument("--episodes", type=int, default=32,
                    help="episodes per dataset (default: %(default)s)")
    ap.add_argument("--first-seed", type=int, default=FIRST_SEED,
                    help="episode i starts from reset(seed=FIRST_SEED + i) "
                         "(default: %(default)s)")
    ap.add_argument("--root", default=None,
                    help="Minari dataset folder (default: MINARI_DATASETS_PATH or ~/.minari)")
    ap.add_argument("--overwrite", action="store_true",
                    help="remake datasets that exist (default: keep one made with the same "
                         "episodes and first seed, refuse another)")
    ap.add_argument("--report", default="results/datasets/datasets.json",
                    help="JSON of what was made, kept or skipped, with the seconds "
                         "(default: %(default)s)")
    ap.add_argument("--no-progress", dest="progress", action="store_false")
    return ap


def _one_dataset(ap: argparse.ArgumentParser, args: argparse.Namespace, rung: Any,
                 policy: str, tuned: dict[str, Any]) -> dict[str, Any]:
    """Make (or keep) the dataset of ``policy`` on ``rung``; returns its report row, whose
    ``status`` is "made", "kept", "n/a" or "failed". ``tuned``: the rung's tuned
    parameters by rung id, filled on first use (one tuning for both policies)."""
    import minari

    from eelenv.baselines.controllers import NotApplicable

    did = dataset_id(rung.id, policy)
    row: dict[str, Any] = {"rung": rung.id, "policy": policy, "dataset": did}
    if _data_path(did).is_dir():
        try:
            prov = provenance(load(rung.id, policy))
        except ValueError as exc:  # not the rung's dataset: never remade over
            ap.error(f"{did}: {exc}")
        same = (prov.get("episodes"), prov.get("first_seed")) == (
            args.episodes, args.first_seed) and stale_scene(rung.id, prov) is None
        if same and not args.overwrite:
            print(f"kept {did}: made with the same episodes and seeds "
                  f"({prov.get('record_seconds', math.nan):.0f} s then)")
            return {**row, "status": "kept", "seconds": prov.get("record_seconds")}
        if not args.overwrite:
            why = stale_scene(rung.id, prov) or (
                f"{prov.get('episodes')} episodes from seed {prov.get('first_seed')}")
            ap.error(f"{did} exists with {why}: give --overwrite to remake it")
        minari.delete_dataset(did)
    try:
        if rung.id not in tuned:
            t0 = time.perf_counter()
            print(f"{rung.id}: tuning on the training seeds as compare does …", flush=True)
            tuned[rung.id] = rung_parameters(rung.id)
            print(f"  tuned in {time.perf_counter() - t0:.0f} s", flush=True)
        ds = make_dataset(rung.id, policy, args.episodes, args.first_seed,
                          tuned=tuned[rung.id], progress=args.progress)
    except NotApplicable as exc:
        print(f"skipped {did}: the {policy} controller does not apply to {rung.id} ({exc})")
        return {**row, "status": "n/a", "note": str(exc)}
    except Exception as exc:  # noqa: BLE001 - counted and reported, the rest runs
        print(f"FAILED {did}: {type(exc).__name__}: {exc}")
        return {**row, "status": "failed", "note": f"{type(exc).__name__}: {exc}"}
    prov = provenance(ds)
    lost = sum(1 for ep in ds.iterate_episodes() if ep.terminations[-1])
    print(f"wrote {did}: {ds.total_episodes} episodes, {ds.total_steps} steps "
          f"({lost} lost before the horizon), {prov['record_seconds']:.1f} s")
    return {**row, "status": "made", "episodes": ds.total_episodes,
            "steps": ds.total_steps, "lost": lost, "seconds": prov["record_seconds"]}


def main(argv: Sequence[str] | None = None) -> int:
    from eelenv.io import atomic_write_json
    from eelenv.validation import check_out_dir

    ap = build_parser()
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes must be at least 1")
    try:
        chosen = rungs(args.tasks)
    except ValueError as exc:
        ap.error(f"--tasks: {exc}")
    if args.report:  # before the work, not after it
        try:
            check_out_dir(Path(args.report).parent, "--report")
        except ValueError as exc:
            ap.error(str(exc))
    _set_root(args.root)
    rows: list[dict[str, Any]] = []
    counts = {"made": 0, "kept": 0, "n/a": 0, "failed": 0}
    tuned: dict[str, Any] = {}
    for rung in chosen:
        for policy in args.policies:
            rows.append(_one_dataset(ap, args, rung, policy, tuned))
            counts[rows[-1]["status"]] += 1
    print(f"datasets: {counts['made']} made, {counts['kept']} kept, {counts['n/a']} skipped "
          f"(policy does not apply), {counts['failed']} failed")
    if args.report:
        atomic_write_json(Path(args.report), {"counts": counts, "rows": rows,
                                              "episodes": args.episodes,
                                              "first_seed": args.first_seed})
    return 1 if counts["failed"] else 0


if __name__ == "__main__":
    raise SystemExit(main())
