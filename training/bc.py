"""Behaviour cloning: an MLP fitted (torch) to a Minari dataset's actions, scored on the ladder.

    python -m eelenv.training.bc --task GardenEelWeak-v0        # one rung
    python -m eelenv.training.bc --task ladder --out results/bc  # every rung, one table
    python -m eelenv.training.bc --task sparse --history 8 --out results/bc-h8  # a window

The rung's dataset (``eelenv.training.datasets``, the expert's by default; made here
with ``--episodes`` episodes if it is missing) gives pairs
(observation, action); the network a = tanh-free MLP(z), z = (obs − μ)/σ with μ, σ
the dataset's observation statistics, is fitted by mean-squared error with Adam
(full-batch epochs over shuffled minibatches, seeded). The result is a
:class:`BCPolicy`: inference in NumPy, weights in a checked ``.npz`` (no pickle),
SB3's ``predict`` signature, actions clipped to [−1, 1], so
:func:`eelenv.baselines.scoring.evaluate` scores it like any controller.

Scored the ladder's way (``eelenv compare --tasks ladder``): on the 32 held-out seeds
(``baselines.scoring.DEFAULT_SEEDS``), score = (c_passive − c)/(c_passive − c_expert)
with a 95 % paired bootstrap interval (``scoring.normalise``), passive and the rung's
expert those of the leaderboard on the same seeds
(:func:`eelenv.baselines.references.reference_scores`). Per rung ``<out>/<scene>/``
gets ``bc.npz`` and ``score.json``; ``<out>/bc.md`` is the table of every rung scored
there (rung, BC score [95 % CI], survival, expert dataset size, fit seconds).
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["BCPolicy", "fit", "main", "score_rung", "table", "training_pairs"]

from eelenv.policies import BCPolicy  # noqa: E402  (NumPy inference, below the baselines)


def fit(observations: np.ndarray, actions: np.ndarray, *, hidden: Sequence[int] = (64, 64),
        epochs: int = 200, batch_size: int = 512, lr: float = 1e-3, seed: int = 0,
        name: str = "bc", history: int = 1) -> BCPolicy:
    """Fit a :class:`BCPolicy` to (input, action) pairs by mean-squared error; the
    inputs are observation windows of ``history`` observations (:func:`training_pairs`)."""
    import torch

    X = np.asarray(observations, dtype=np.float64)
    Y = np.asarray(actions, dtype=np.float64)
    if X.ndim != 2 or Y.ndim != 2 or X.shape[0] != Y.shape[0] or X.shape[0] < 2:
        raise ValueError(f"observations and actions must be (N, d) arrays with the same "
                         f"N ≥ 2, got {X.shape} and {Y.shape}")
    if not (np.isfinite(X).all() and np.isfinite(Y).all()):
        raise ValueError("observations and actions must be finite")
    for arg, v in (("epochs", epochs), ("batch_size", batch_size)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise ValueError(f"{arg} must be a positive integer, got {v!r}")
    mean, std = X.mean(axis=0), X.std(axis=0)
    std = np.where(std > 1e-8, std, 1.0)  # a constant input (e.g. no flow noise): pass
    Z = (X - mean) / std
    gen = torch.Generator().manual_seed(seed)
    torch.manual_seed(seed)
    sizes = [X.shape[1], *hidden, Y.shape[1]]
    layers: list[Any] = []
    for i in range(len(sizes) - 1):
        layers.append(torch.nn.Linear(sizes[i], sizes[i + 1], dtype=torch.float64))
        if i < len(sizes) - 2:
            layers.append(torch.nn.Tanh())
    net = torch.nn.Sequential(*layers)
    opt = torch.optim.Adam(net.parameters(), lr=lr)
    Zt, Yt = torch.from_numpy(Z), torch.from_numpy(Y)
    n = Zt.shape[0]
    for _ in range(epochs):
        perm = torch.randperm(n, generator=gen)
        for start in range(0, n, batch_size):
            idx = perm[start:start + batch_size]
            loss = torch.mean((net(Zt[idx]) - Yt[idx]) ** 2)
            opt.zero_grad()
            loss.backward()
            opt.step()
    lin = [m for m in net if isinstance(m, torch.nn.Linear)]
    return BCPolicy(mean, std, [m.weight.detach().numpy().T.copy() for m in lin],
                    [m.bias.detach().numpy().copy() for m in lin], name=name,
                    history=history)


def training_pairs(dataset: Any, history: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """(input, action) of every step: the window of the ``history`` observations up to
    the one before the action, newest first, the first observation repeated before the
    episode's start (:class:`BCPolicy`'s input)."""
    obs, act = [], []
    for ep in dataset.iterate_episodes():
        o = np.asarray(ep.observations)[:-1]
        T = o.shape[0]
        lag = np.maximum(np.arange(T)[:, None] - np.arange(history)[None, :], 0)
        obs.append(o[lag].reshape(T, -1))
        act.append(np.asarray(ep.actions))
    return np.concatenate(obs), np.concatenate(act)


def score_rung(task: str, out: Path, *, policy: str = "expert", episodes: int = 32,
               hidden: Sequence[int] = (64, 64), epochs: int = 200, seed: int = 0,
               history: int = 1,
               seeds: Sequence[int] | None = None, progress: bool = True) -> dict[str, Any]:
    """Fit BC on the rung's ``policy`` dataset and score it the ladder's way.

    The references (passive, the rung's expert) are the leaderboard's
    (:func:`eelenv.baselines.references.reference_scores`, kept on disk). Returns the
    record written to ``<out>/<scene>/score.json``.
    """
    from eelenv.baselines.scoring import DEFAULT_SEEDS, evaluate, normalise
    from eelenv.io import atomic_write_json
    from eelenv.tasks import rung_of, scene_of

    from .datasets import dataset_id, load, make_dataset, provenance, stale_scene

    rung = rung_of(task)
    seeds = tuple(int(s) for s in (DEFAULT_SEEDS if seeds is None else seeds))
    folder = Path(out) / rung.scene
    try:
        ds = load(rung.id, policy)
    except FileNotFoundError:
        print(f"{rung.id}: no {policy} dataset yet, making it ({episodes} episodes)",
              flush=True)
        ds = make_dataset(rung.id, policy, episodes, progress=progress)
    prov = provenance(ds)
    stale = stale_scene(rung.id, prov)
    if stale is not None:
        raise ValueError(f"{dataset_id(rung.id, policy)} was recorded on {stale}: remake it "
                         f"(python -m eelenv.training.datasets --tasks {rung.id} --overwrite)")
    X, Y = training_pairs(ds, history)
    t0 = time.perf_counter()
    pol = fit(X, Y, hidden=hidden, epochs=epochs, seed=seed, name=f"bc ({policy})",
              history=history)
    fit_seconds = time.perf_counter() - t0
    pol.save(folder / "bc.npz")
    scene = scene_of(rung.scene)
    t0 = time.perf_counter()
    s = evaluate(pol, scene, seeds=seeds, kicks=0, growth_rate=False, name="bc",
                 normalise_score=False)
    from eelenv.baselines.references import reference_scores

    print(f"{rung.id}: the references (passive, the rung's expert) on {len(seeds)} held-out "
          f"seeds: computed once per code version and kept on disk …", flush=True)
    got = reference_scores(scene, seeds)
    if isinstance(got, str):
        raise RuntimeError(f"{rung.id}: {got}")
    refs = (got["passive"], got["expert"])
    rows = normalise({"passive": refs[0], "expert": refs[1], "bc": s})
    bc = rows["bc"]
    rec = {"rung": rung.id, "task": rung.scene, "policy": policy,
           "dataset": dataset_id(rung.id, policy), "dataset_episodes": ds.total_episodes,
           "dataset_steps": ds.total_steps, "dataset_commit": prov.get("commit"),
           "hidden": list(hidden), "epochs": epochs, "seed": seed, "history": history,
           "fit_seconds": fit_seconds, "eval_seconds": time.perf_counter() - t0,
           "seeds": list(seeds), "score": bc.score, "score_ci": list(bc.score_ci),
           "survival": bc.survival, "cost_rate": bc.cost_rate,
           "passive_cost_rate": refs[0].cost_rate, "expert_cost_rate": refs[1].cost_rate,
           "expert_survival": refs[1].survival}
    atomic_write_json(folder / "score.json", _jsonable(rec))
    return rec


def _jsonable(obj: Any) -> Any:
    from .datasets import _plain

    return _plain(obj)


def table(records: Sequence[dict[str, Any]]) -> str:
    """The BC rows as one markdown table, ladder order."""
    lines = ["| rung | history | BC score [95 % CI] | survival | expert survival | expert "
             "dataset (episodes, pairs) | fit seconds |", "|---|---|---|---|---|---|---|"]
    for r in records:
        lo, hi = r["score_ci"]
        sc = (f"{r['score']:.4g} [{lo:.4g}, {hi:.4g}]"
              if isinstance(r["score"], float) else str(r["score"]))
        lines.append(f"| `{r['rung']}` | {r.get('history', 1)} | {sc} | {r['survival']:.2g} | "
                     f"{r['expert_survival']:.2g} | {r['dataset_episodes']}, "
                     f"{r['dataset_steps']} | {r['fit_seconds']:.1f} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    from eelenv.io import atomic_write_bytes
    from eelenv.tasks import LADDER

    from .datasets import POLICIES, rungs

    ap = argparse.ArgumentParser(prog="python -m eelenv.training.bc",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", nargs="+", default=["ladder"], metavar="TASK",
                    help="ladder rungs by id or preset name, or 'ladder' (default): "
                         + ", ".join(r.id for r in LADDER))
    ap.add_argument("--policy", choices=POLICIES, default="expert",
                    help="whose rollouts to clone (default: %(default)s)")
    ap.add_argument("--episodes", type=int, default=32,
                    help="dataset episodes when the dataset is made here (default: "
                         "%(default)s)")
    ap.add_argument("--hidden", type=int, nargs="*", default=[64, 64],
                    help="hidden layer sizes; none: a linear law (default: 64 64)")
    ap.add_argument("--epochs", type=int, default=200, help="(default: %(default)s)")
    ap.add_argument("--history", type=int, default=1,
                    help="observations in the clone's input window, newest first "
                         "(default: %(default)s: memoryless)")
    ap.add_argument("--seed", type=int, default=0, help="(default: %(default)s)")
    ap.add_argument("--root", default=None,
                    help="Minari dataset folder (default: MINARI_DATASETS_PATH or ~/.minari)")
    ap.add_argument("--out", default="results/bc",
                    help="folder of <scene>/bc.npz, score.json and bc.md (default: "
                         "%(default)s)")
    ap.add_argument("--no-progress", dest="progress", action="store_false")
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.epochs < 1 or args.history < 1:
        ap.error("--episodes, --epochs and --history must be at least 1")
    try:
        chosen = rungs(args.task)
    except ValueError as exc:
        ap.error(f"--task: {exc}")
    from .datasets import _set_root

    _set_root(args.root)
    out = Path(args.out)
    failed = 0
    for rung in chosen:
        t0 = time.perf_counter()
        try:
            rec = score_rung(rung.id, out, policy=args.policy, episodes=args.episodes,
                             hidden=args.hidden, epochs=args.epochs, seed=args.seed,
                             history=args.history,
                             progress=args.progress)
        except Exception as exc:  # noqa: BLE001 - reported and counted; the others run
            print(f"FAILED {rung.id}: {type(exc).__name__}: {exc}", flush=True)
            failed += 1
            continue
        print(f"{rung.id}: BC score {rec['score']:.4g} [{rec['score_ci'][0]:.4g}, "
              f"{rec['score_ci'][1]:.4g}], survival {rec['survival']:.2g} "
              f"({time.perf_counter() - t0:.0f} s)", flush=True)
    # the table of every rung scored in this folder (earlier runs included), ladder order
    records = []
    for r in LADDER:
        p = out / r.scene / "score.json"
        if p.exists():
            rec = json.loads(p.read_text())
            if (rec.get("policy"), rec.get("history", 1)) == (args.policy, args.history):
                records.append(rec)
    text = table(records)
    atomic_write_bytes(out / "bc.md", (text + "\n").encode())
    print(text)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
