"""Trained policies as controllers: load a model file, apply its observation normalisation.

A model is an SB3 ``.zip`` with a sidecar ``<stem>.vecnormalize.npz`` beside it
holding the algorithm name and the ``VecNormalize`` observation statistics (mean,
var, epsilon, clip) — plain arrays, no pickle. :func:`load_policy` returns an
object with SB3's ``predict`` that normalises raw env observations exactly as
training did, so ``baselines.scoring.evaluate`` can score it like any controller.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["NormalizedPolicy", "export_policy", "load_policy", "shipped_policy_path",
           "sidecar_path"]

def shipped_policy_path(scene: str = "default") -> Path:
    """Path of the PPO policy shipped for ``scene``: ``eelenv/data/ppo_<scene>.zip``.

    Shipped: "default" and "forward", each trained on its own scene only (a base
    posture is a different task: the default-scene policy loses the forward
    posture). ``ppo_<scene>.command.txt`` beside it holds the command that made it.
    The path is returned whether or not it exists (check ``.exists()``).
    """
    import eelenv

    return Path(eelenv.__file__).resolve().parent / "data" / f"ppo_{scene}.zip"


def sidecar_path(model_path: str | Path) -> Path:
    """``<stem>.vecnormalize.npz`` next to ``<stem>.zip``."""
    p = Path(model_path)
    return p.with_name(p.stem + ".vecnormalize.npz")


class NormalizedPolicy:
    """``model.predict`` on ``clip((obs − mean)/sqrt(var + eps), ±clip)``.

    Parameters
    ----------
    model : SB3 algorithm
    mean, var : (obs_dim,) arrays or None
        Observation statistics; None means no normalisation.
    epsilon, clip_obs : float
    name : str
    """

    def __init__(self, model: Any, mean: np.ndarray | None = None,
                 var: np.ndarray | None = None, epsilon: float = 1e-8,
                 clip_obs: float = 10.0, name: str = "ppo") -> None:
        self.model, self.name = model, name
        self.mean = None if mean is None else np.asarray(mean, dtype=np.float64)
        self.std = None if var is None else np.sqrt(np.asarray(var, dtype=np.float64)
                                                    + epsilon)
        self.clip_obs = float(clip_obs)

    def normalize(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float32)
        if self.mean is None:
            return obs
        z = np.clip((obs - self.mean) / self.std, -self.clip_obs, self.clip_obs)
        return z.astype(np.float32)

    def predict(self, obs: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """Actions for raw env observations (one (obs_dim,) or a batch (N, obs_dim))."""
        return self.model.predict(self.normalize(obs), state=state,
                                  episode_start=episode_start, deterministic=deterministic)


def _algo_class(algo: str) -> Any:
    from stable_baselines3 import PPO, SAC

    classes = {"ppo": PPO, "sac": SAC}
    if algo not in classes:
        raise ValueError(f"unknown algo {algo!r} in the model's sidecar; "
                         f"expected one of {list(classes)}")
    return classes[algo]


def export_policy(model: Any, obs_rms: Any, path: str | Path, algo: str,
                  clip_obs: float = 10.0, epsilon: float = 1e-8) -> Path:
    """Write ``path`` (SB3 zip) and its sidecar (algo + observation statistics)."""
    import io

    from eelenv.io import atomic_write_bytes

    path = Path(path)
    if path.suffix != ".zip":
        raise ValueError(f"model path must end in .zip, got {path}")
    buf = io.BytesIO()
    model.save(buf)
    atomic_write_bytes(path, buf.getvalue())
    side = io.BytesIO()
    arrays: dict[str, Any] = {"algo": np.array(algo), "epsilon": np.array(epsilon),
                              "clip_obs": np.array(clip_obs)}
    if obs_rms is not None:
        arrays["mean"] = np.asarray(obs_rms.mean, dtype=np.float64)
        arrays["var"] = np.asarray(obs_rms.var, dtype=np.float64)
    np.savez(side, **arrays)
    atomic_write_bytes(sidecar_path(path), side.getvalue())
    return path


def load_policy(path: str | Path, device: str = "cpu", name: str | None = None
                ) -> NormalizedPolicy:
    """A trained model as a controller with SB3's ``predict(obs, state, episode_start,
    deterministic=True)``, applying the saved observation normalisation.

    Parameters
    ----------
    path : str or Path
        An SB3 ``.zip``; its sidecar ``<stem>.vecnormalize.npz`` (written by
        :func:`export_policy`) names the algorithm and holds the statistics. Without
        a sidecar the model is loaded as PPO with raw observations.
    """
    path = Path(path)
    if not path.exists():
        raise ValueError(f"policy file {path} does not exist")
    side = sidecar_path(path)
    mean = var = None
    eps, clip, algo = 1e-8, 10.0, "ppo"
    if side.exists():
        with np.load(side, allow_pickle=False) as z:
            algo = str(z["algo"])
            eps, clip = float(z["epsilon"]), float(z["clip_obs"])
            if "mean" in z:
                mean, var = z["mean"], z["var"]
    model = _algo_class(algo).load(path, device=device)
    return NormalizedPolicy(model, mean, var, epsilon=eps, clip_obs=clip,
                            name=name or path.stem)
