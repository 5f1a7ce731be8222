"""A behaviour-cloned policy evaluated in NumPy (no torch at inference)."""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .literals import MAX_LAYER_UNITS, MAX_LAYERS


class BCPolicy:
    """A cloned policy: ``a = clip(W_L … tanh(W_1 z + b_1) … + b_L, ±1)``.

    The input is the last ``history`` observations, newest first,
    h_t = (o_t, o_{t−1}, …, o_{t−k+1}) with o_j = o_0 for j < 0 (the episode's first
    observation repeated), standardised: z = (h_t − mean)/std. With ``history`` 1 the
    policy is memoryless; otherwise ``predict`` carries the window as its state (SB3's
    ``state``/``episode_start``), as :func:`eelenv.baselines.scoring.evaluate` passes it.

    Parameters
    ----------
    mean, std : ndarray (history · obs_dim,)
        Statistics of the stacked input.
    weights, biases : lists of ndarray
        Layer ℓ maps R^{d_ℓ} → R^{d_{ℓ+1}} as ``x @ weights[ℓ] + biases[ℓ]``; tanh
        between layers (none after the last; no hidden layer: a linear law).
    name : str
    history : int
        Observations in the input window (≥ 1).
    """

    def __init__(self, mean: np.ndarray, std: np.ndarray, weights: list[np.ndarray],
                 biases: list[np.ndarray], name: str = "bc", history: int = 1) -> None:
        if len(weights) != len(biases) or not weights:
            raise ValueError("weights and biases must be non-empty lists of equal length")
        if isinstance(history, bool) or not isinstance(history, (int, np.integer)) \
                or history < 1:
            raise ValueError(f"history must be a positive integer, got {history!r}")
        _check_bc({"mean": mean, "std": std,
                   **{f"weights[{i}]": w for i, w in enumerate(weights)},
                   **{f"biases[{i}]": b for i, b in enumerate(biases)}},
                  len(weights), int(history), "", w="weights[{}]", b="biases[{}]")
        self.history = int(history)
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
        """SB3's signature; ``state`` is the (N, history, obs_dim) window, reset to the
        current observation where ``episode_start`` is True (or ``state`` is None)."""
        o = np.atleast_2d(np.asarray(obs, dtype=np.float64))
        if self.history == 1:
            a = self.act(o)
            return (a[0] if np.ndim(obs) == 1 else a).astype(np.float32), None
        N = o.shape[0]
        # SB3's convention: episode_start None means no copy starts (only state None resets)
        starts = (np.ones(N, dtype=bool) if state is None
                  else np.zeros(N, dtype=bool) if episode_start is None
                  else np.broadcast_to(np.asarray(episode_start, dtype=bool), (N,)))
        if state is None:
            window = np.repeat(o[:, None, :], self.history, axis=1)
        else:
            window = np.concatenate([o[:, None, :], np.asarray(state)[:, :-1]], axis=1)
            window[starts] = o[starts, None, :]
        a = self.act(window.reshape(N, -1))
        return (a[0] if np.ndim(obs) == 1 else a).astype(np.float32), window

    def save(self, path: str | Path) -> Path:
        from eelenv.io import atomic_write_npz

        arrays = {"mean": self.mean, "std": self.std, "layers": np.array(len(self.weights)),
                  "history": np.array(self.history)}
        for i, (w, b) in enumerate(zip(self.weights, self.biases)):
            arrays[f"w{i}"], arrays[f"b{i}"] = w, b
        atomic_write_npz(Path(path), arrays)
        return Path(path)

    @classmethod
    def load(cls, path: str | Path, name: str | None = None) -> BCPolicy:
        """Read a policy written by :meth:`save` (hash checked; plain arrays only)."""
        from eelenv.io import read_npz

        from ..validation import check_int

        z = read_npz(Path(path))
        where = f"{path}: "
        for key in ("layers", "mean", "std"):
            if key not in z:
                raise ValueError(f"{where}{key} missing (not a BC policy file)")
        counts = {}
        for key in ("layers", "history"):
            a = z.get(key, np.array(1))
            if a.shape != () or a.dtype.kind not in "iu":
                raise ValueError(f"{where}{key} must be a whole number, got {a!r}")
            counts[key] = check_int(a.item(), f"{where}{key}", 1,
                                    MAX_LAYERS + 1 if key == "layers" else None)
        layers = counts["layers"]
        for key in sorted(z):
            m = re.fullmatch(r"[wb](\d+)", key)
            if key not in ("layers", "history", "mean", "std") and (
                    m is None or int(m.group(1)) >= layers):
                raise ValueError(f"{where}layers is {layers}, but the file holds {key!r}")
        for i in range(layers):
            for key in (f"w{i}", f"b{i}"):
                if key not in z:
                    raise ValueError(f"{where}layers is {layers}, but {key} is missing")
        _check_bc(z, layers, counts["history"], where)
        return cls(z["mean"], z["std"], [z[f"w{i}"] for i in range(layers)],
                   [z[f"b{i}"] for i in range(layers)], name=name or Path(path).stem,
                   history=counts["history"])


def _check_bc(arrays: Mapping[str, Any], layers: int, history: int, where: str, *,
              w: str = "w{}", b: str = "b{}") -> None:
    """A BC policy's arrays (named ``mean``, ``std``, ``w.format(i)``, ``b.format(i)``)
    are finite numbers that chain: mean and std (d,), std > 0, layer i's weights
    (d_i, d_i+1) and bias (d_i+1,), d_0 = d a multiple of ``history``, each layer at
    most :data:`MAX_LAYER_UNITS` wide; ``ValueError`` naming ``where`` and the entry."""
    names = ["mean", "std", *(n.format(i) for i in range(layers) for n in (w, b))]
    got = {}
    for key in names:
        try:
            a = np.asarray(arrays[key])
        except (TypeError, ValueError):
            raise ValueError(f"{where}{key} must be an array of numbers") from None
        if a.dtype.kind not in "fiu":
            raise ValueError(f"{where}{key} must be numbers, got {a.dtype}")
        if not np.isfinite(a).all():
            raise ValueError(f"{where}{key} holds NaN or infinite values")
        got[key] = a
    w0 = got[w.format(0)]
    if w0.ndim != 2:
        raise ValueError(f"{where}{w.format(0)} must be a 2-D array, got shape {w0.shape}")
    d = w0.shape[0]
    for key in ("mean", "std"):
        if got[key].shape != (d,):
            raise ValueError(f"{where}{key} has shape {got[key].shape}, but "
                             f"{w.format(0)} reads {d} inputs")
    if (got["std"] <= 0).any():
        raise ValueError(f"{where}std must be positive (it divides the input), got "
                         f"{float(got['std'].min())!r}")
    if d % history:
        raise ValueError(f"{where}history {history} does not divide the input size {d}")
    rows = d
    for i in range(layers):
        wi, bi = got[w.format(i)], got[b.format(i)]
        if wi.ndim != 2 or wi.shape[0] != rows:
            raise ValueError(f"{where}{w.format(i)} has shape {wi.shape}, expected "
                             f"({rows}, n): layer {i} reads {rows} inputs")
        if wi.shape[1] > MAX_LAYER_UNITS or wi.shape[1] < 1:
            raise ValueError(f"{where}{w.format(i)}: each layer has 1 to at most "
                             f"{MAX_LAYER_UNITS} units, got {wi.shape[1]}")
        if bi.shape != (wi.shape[1],):
            raise ValueError(f"{where}{b.format(i)} has shape {bi.shape}, expected "
                             f"({wi.shape[1]},)")
        rows = wi.shape[1]
