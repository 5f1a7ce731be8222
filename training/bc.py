"""Behaviour cloning: an MLP fitted (torch) to a Minari dataset's actions.

    python -m eelenv.training.bc --task default --policy expert --out runs/bc-default

The dataset (``eelenv.training.datasets``; made here if it is missing) gives pairs
(observation, action); the network a = tanh-free MLP(z), z = (obs − μ)/σ with μ, σ
the dataset's observation statistics, is fitted by mean-squared error with Adam
(full-batch epochs over shuffled minibatches, seeded). The result is a
:class:`BCPolicy`: inference in NumPy, weights in a checked ``.npz`` (no pickle),
SB3's ``predict`` signature, actions clipped to [−1, 1], so
:func:`eelenv.baselines.scoring.evaluate` scores it like any controller.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["BCPolicy", "fit", "main"]


class BCPolicy:
    """A cloned policy: ``a = clip(W_L … tanh(W_1 z + b_1) … + b_L, ±1)``.

    Parameters
    ----------
    mean, std : ndarray (obs_dim,)
        Observation statistics (z = (obs − mean)/std).
    weights, biases : lists of ndarray
        Layer ℓ maps R^{d_ℓ} → R^{d_{ℓ+1}} as ``x @ weights[ℓ] + biases[ℓ]``; tanh
        between layers (none after the last; no hidden layer: a linear law).
    name : str
    """

    def __init__(self, mean: np.ndarray, std: np.ndarray, weights: list[np.ndarray],
                 biases: list[np.ndarray], name: str = "bc") -> None:
        if len(weights) != len(biases) or not weights:
            raise ValueError("weights and biases must be non-empty lists of equal length")
        self.mean = np.asarray(mean, dtype=np.float64)
        self.std = np.asarray(std, dtype=np.float64)
        self.weights = [np.asarray(w, dtype=np.float64) for w in weights]
        self.biases = [np.asarray(b, dtype=np.float64) for b in biases]
        self.name = name

    def act(self, obs: np.ndarray) -> np.ndarray:
        x = (np.atleast_2d(np.asarray(obs, dtype=np.float64)) - self.mean) / self.std
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            x = x @ w + b
            if i < len(self.weights) - 1:
                x = np.tanh(x)
        return np.clip(x, -1.0, 1.0)

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        a = self.act(obs)
        return (a[0] if np.ndim(obs) == 1 else a).astype(np.float32), None

    def save(self, path: str | Path) -> Path:
        from eelenv.io import atomic_write_npz

        arrays = {"mean": self.mean, "std": self.std, "layers": np.array(len(self.weights))}
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            arrays[f"w{i}"], arrays[f"b{i}"] = w, b
        atomic_write_npz(Path(path), arrays)
        return Path(path)

    @classmethod
    def load(cls, path: str | Path, name: str | None = None) -> BCPolicy:
        """Read a policy written by :meth:`save` (hash checked; plain arrays only)."""
        from eelenv.io import read_npz

        z = read_npz(Path(path))
        layers = int(z["layers"])
        return cls(z["mean"], z["std"], [z[f"w{i}"] for i in range(layers)],
                   [z[f"b{i}"] for i in range(layers)], name=name or Path(path).stem)


def fit(observations: np.ndarray, actions: np.ndarray, *, hidden: Sequence[int] = (64, 64),
        epochs: int = 200, batch_size: int = 512, lr: float = 1e-3, seed: int = 0,
        name: str = "bc") -> BCPolicy:
    """Fit a :class:`BCPolicy` to (observation, action) pairs by mean-squared error."""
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
                    [m.bias.detach().numpy().copy() for m in lin], name=name)


def _pairs(dataset: Any) -> tuple[np.ndarray, np.ndarray]:
    """(observation, action) of every step: the observation before each action."""
    obs, act = [], []
    for ep in dataset.iterate_episodes():
        obs.append(np.asarray(ep.observations)[:-1])
        act.append(np.asarray(ep.actions))
    return np.concatenate(obs), np.concatenate(act)


def main(argv: Sequence[str] | None = None) -> int:
    from eelenv.tasks import SCENES

    from .datasets import POLICIES, dataset_id, make_dataset

    ap = argparse.ArgumentParser(prog="python -m eelenv.training.bc",
                                 description=__doc__.split("\n\n")[0])
    ap.add_argument("--task", choices=list(SCENES), default="default",
                    help="named task (default: %(default)s)")
    ap.add_argument("--policy", choices=POLICIES, default="expert",
                    help="whose rollouts to clone (default: %(default)s)")
    ap.add_argument("--episodes", type=int, default=64,
                    help="dataset episodes when the dataset is made here (default: "
                         "%(default)s)")
    ap.add_argument("--hidden", type=int, nargs="*", default=[64, 64],
                    help="hidden layer sizes; none: a linear law (default: 64 64)")
    ap.add_argument("--epochs", type=int, default=200, help="(default: %(default)s)")
    ap.add_argument("--seed", type=int, default=0, help="(default: %(default)s)")
    ap.add_argument("--out", required=True, help="folder for bc.npz and score.json")
    args = ap.parse_args(argv)
    import json

    import minari
    from eelenv.baselines.scoring import DEFAULT_SEEDS, evaluate

    from eelenv.io import atomic_write_json
    from eelenv.tasks import scene_of

    did = dataset_id(args.task, args.policy)
    try:
        ds = minari.load_dataset(did)
    except (FileNotFoundError, ValueError):
        ds = make_dataset(args.task, args.policy, args.episodes)
    X, Y = _pairs(ds)
    pol = fit(X, Y, hidden=args.hidden, epochs=args.epochs, seed=args.seed,
              name=f"bc ({args.policy})")
    out = Path(args.out)
    pol.save(out / "bc.npz")
    s = evaluate(pol, scene_of(args.task), seeds=DEFAULT_SEEDS, kicks=0, growth_rate=False,
                 name=pol.name)
    rep = {"task": args.task, "policy": args.policy, "dataset": did, "pairs": len(X),
           "cost_rate": s.cost_rate, "survival": s.survival}
    atomic_write_json(out / "score.json", rep)
    print(json.dumps(rep))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
