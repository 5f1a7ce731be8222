"""Policy files: a model zip, its checked sidecar, and the policies shipped per task.

A model is an SB3 ``.zip`` with a sidecar ``<stem>.sidecar.npz`` beside it holding
the algorithm name, the ``VecNormalize`` observation statistics (mean, var, epsilon,
clip) and the SHA-256 of the zip — a checked ``.npz`` of plain arrays, no pickle.
:func:`load_policy` returns a :class:`NormalizedPolicy`, which normalises raw env
observations exactly as training did.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .loading import ALGOS, load_model

#: The sidecar of ``<stem>.zip`` is ``<stem>`` + SIDECAR_SUFFIX; files written before
#: the rename carry LEGACY_SIDECAR_SUFFIX (the same content), read when no new one is there.
SIDECAR_SUFFIX = ".sidecar.npz"
LEGACY_SIDECAR_SUFFIX = ".vecnormalize.npz"


def sidecar_path(model_path: str | Path) -> Path:
    """``<stem>.sidecar.npz`` next to ``<stem>.zip``: where a sidecar is written."""
    p = Path(model_path)
    return p.with_name(p.stem + SIDECAR_SUFFIX)


def existing_sidecar(model_path: str | Path) -> Path:
    """The sidecar to read for ``<stem>.zip``: ``<stem>.sidecar.npz``, else a legacy
    ``<stem>.vecnormalize.npz`` if only that exists, else the new path (absent)."""
    new = sidecar_path(model_path)
    p = Path(model_path)
    old = p.with_name(p.stem + LEGACY_SIDECAR_SUFFIX)
    return old if not new.exists() and old.exists() else new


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


def export_policy(model: Any, obs_rms: Any, path: str | Path, algo: str,
                  clip_obs: float = 10.0, epsilon: float = 1e-8) -> Path:
    """Write ``path`` (SB3 zip) and its sidecar (algo, observation statistics and the
    zip's SHA-256, as a checked ``.npz``)."""
    from eelenv.io import atomic_write_bytes, atomic_write_npz, sha256_hex

    path = Path(path)
    if path.suffix != ".zip":
        raise ValueError(f"model path must end in .zip, got {path}")
    buf = io.BytesIO()
    model.save(buf)
    payload = buf.getvalue()
    atomic_write_bytes(path, payload)
    arrays: dict[str, Any] = {"algo": np.array(algo), "epsilon": np.array(epsilon),
                              "clip_obs": np.array(clip_obs),
                              "sha256": np.array(sha256_hex(payload))}
    if obs_rms is not None:
        arrays["mean"] = np.asarray(obs_rms.mean, dtype=np.float64)
        arrays["var"] = np.asarray(obs_rms.var, dtype=np.float64)
    atomic_write_npz(sidecar_path(path), arrays)
    return path


def load_policy(path: str | Path, device: str = "cpu", name: str | None = None
                ) -> NormalizedPolicy:
    """A trained model as a controller with SB3's ``predict(obs, state, episode_start,
    deterministic=True)``, applying the saved observation normalisation.

    The zip is read by :func:`load_model`: nothing in it is unpickled (an entry
    edited to carry code, e.g. ``lr_schedule``, is never decoded), and the model is
    for prediction (its training schedules are not restored). The zip must still
    come from a source you trust: its weights and plain settings are what the
    policy does.

    Parameters
    ----------
    path : str or Path
        An SB3 ``.zip``; its sidecar ``<stem>.sidecar.npz`` (written by
        :func:`export_policy`) names the algorithm, holds the statistics and the
        zip's SHA-256. The sidecar and its hash are required (every shipped policy
        has them): a zip without them is refused, not loaded unchecked.

    Notes
    -----
    The sidecar's entries are checked before they are used: ``algo`` one of
    :data:`ALGOS`; ``epsilon`` positive and finite; ``clip_obs`` positive (``inf``:
    no clip, as in a folded policy); ``mean`` and ``var`` together or not at all,
    finite, of the model's observation shape, ``var`` ≥ 0. In the zip, every
    ``.pth`` entry must read as plain tensors, and the network's sizes are bounded
    (:func:`check_policy_kwargs`: at most :data:`MAX_LAYERS` hidden layers of at most
    :data:`MAX_LAYER_UNITS` units) before anything is allocated.

    Raises
    ------
    ValueError
        Naming the file and the entry: missing, no sidecar or no hash, damaged (the
        hash differs), an entry out of its range or of the wrong shape, pickled
        weights, a network larger than the bounds, or not a model this loads.
    """
    from eelenv.io import read_npz

    path = Path(path)
    if not path.exists():
        raise ValueError(f"policy file {path} does not exist")
    data = path.read_bytes()
    side = existing_sidecar(path)
    if not side.exists():
        raise ValueError(f"{path}: no sidecar {side.name} beside it (it names the algorithm "
                         f"and holds the zip's SHA-256, which is required; write both with "
                         f"eelenv.policies.export_policy)")
    z = read_npz(side)
    algo, eps, clip = _checked_sidecar(z, side, path, data)
    model = load_model(data, algo, device=device, label=str(path))
    mean, var = _checked_statistics(z, side, model)
    return NormalizedPolicy(model, mean, var, epsilon=eps, clip_obs=clip,
                            name=name or path.stem)


def _checked_sidecar(z: Mapping[str, np.ndarray], side: Path, path: Path, data: bytes
                     ) -> tuple[str, float, float]:
    """The sidecar's algo, epsilon and clip_obs, checked with its hash and its mean/var pair."""
    from eelenv.io import sha256_hex

    algo = _side_text(z, "algo", side)
    if algo not in ALGOS:
        raise ValueError(f"{side}: algo must be one of {ALGOS}, got {algo!r}")
    if "sha256" not in z:
        raise ValueError(f"{side}: no entry 'sha256' (the SHA-256 of {path.name}, required: "
                         f"an unchecked zip is not loaded)")
    if _side_text(z, "sha256", side) != sha256_hex(data):
        raise ValueError(f"{path}: its SHA-256 differs from the one in {side.name} "
                         f"(damaged, or not the file exported with it)")
    eps = _side_real(z, "epsilon", side)
    clip = _side_real(z, "clip_obs", side)
    if not (math.isfinite(eps) and eps > 0):
        raise ValueError(f"{side}: epsilon must be a positive finite number, got {eps!r}")
    if not clip > 0:  # +inf: nothing clipped (a folded policy)
        raise ValueError(f"{side}: clip_obs must be positive (or inf), got {clip!r}")
    if ("mean" in z) != ("var" in z):
        raise ValueError(f"{side}: mean and var come together, got only "
                         f"{'mean' if 'mean' in z else 'var'}")
    return algo, eps, clip


def _checked_statistics(z: Mapping[str, np.ndarray], side: Path, model: Any
                        ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The sidecar's mean and var (None, None without them), checked against the model."""
    mean = var = None
    if "mean" in z:
        shape = tuple(model.observation_space.shape)
        mean, var = z["mean"], z["var"]
        for key, a in (("mean", mean), ("var", var)):
            if a.dtype.kind not in "fiu" or a.shape != shape:
                raise ValueError(f"{side}: {key} must be numbers of the model's observation "
                                 f"shape {shape}, got {a.dtype} of shape {a.shape}")
            if not np.isfinite(a).all():
                raise ValueError(f"{side}: {key} holds NaN or infinite values")
        if (var < 0).any():
            raise ValueError(f"{side}: var must be non-negative, got {float(var.min())!r}")
    return mean, var


def _side_text(z: Mapping[str, np.ndarray], key: str, side: Path) -> str:
    """A sidecar's text entry (a 0-d string array)."""
    if key not in z:
        raise ValueError(f"{side}: no entry {key!r}")
    a = z[key]
    if a.shape != () or a.dtype.kind != "U":
        raise ValueError(f"{side}: {key} must be a text, got {a.dtype} of shape {a.shape}")
    return str(a)


def _side_real(z: Mapping[str, np.ndarray], key: str, side: Path) -> float:
    """A sidecar's number (a 0-d numeric array; NaN is refused)."""
    if key not in z:
        raise ValueError(f"{side}: no entry {key!r}")
    a = z[key]
    if a.shape != () or a.dtype.kind not in "fiu" or math.isnan(float(a)):
        got = repr(a.item()) if a.size == 1 else f"an array of shape {a.shape}"
        raise ValueError(f"{side}: {key} must be a number, got {got}")
    return float(a)


def shipped_policy_path(scene: str = "default") -> Path:
    """Path of the learned policy shipped for ``scene`` (a scene name of
    :mod:`eelenv.tasks`): ``eelenv/data/<algo>_<scene>.zip``, at most one algorithm
    per scene (two is a ``ValueError``).

    Each was trained on its own scene only (a base posture is a different task: the
    default-scene policy loses the forward posture). ``<algo>_<scene>.command.txt``
    beside it holds the commands that made it and its scores. Without one, the PPO
    path is returned, which does not exist (check ``.exists()``).
    """
    import eelenv

    data = Path(eelenv.__file__).resolve().parent / "data"
    found = [data / f"{a}_{scene}.zip" for a in ALGOS if (data / f"{a}_{scene}.zip").exists()]
    if len(found) > 1:
        raise ValueError(f"more than one policy ships for scene {scene!r}: "
                         f"{[p.name for p in found]}")
    return found[0] if found else data / f"ppo_{scene}.zip"


def shipped_clone_path(scene: str) -> Path:
    """``eelenv/data/bc_<scene>.npz``: the expert's behaviour clone shipped for ``scene``
    (a scene name of :mod:`eelenv.tasks`; check ``.exists()``)."""
    import eelenv

    return Path(eelenv.__file__).resolve().parent / "data" / f"bc_{scene}.npz"


#: The suffix of a shipped learned policy's name (``"sac (shipped)"``): the label of
#: its comparison row.
SHIPPED_SUFFIX = " (shipped)"


def shipped_policy(scene: str, *, name: str | None = None, missing_ok: bool = True) -> Any:
    """The learned policy shipped for the preset ``scene`` (:func:`load_policy`, named
    ``name``, by default ``"<algo> (shipped)"``), or None when none ships for it.

    Without torch or stable-baselines3 (the ``[rl]`` extra): None when ``missing_ok``,
    else the ``ImportError``.
    """
    path = shipped_policy_path(scene)
    if not path.exists():
        return None
    try:
        return load_policy(path, name=name or shipped_algo(path) + SHIPPED_SUFFIX)
    except ImportError:
        if missing_ok:
            return None
        raise


def shipped_model_path(task: str) -> Path:
    """The file of the learned policy shipped for ``task``, a ladder id
    (``"GardenEelGusts-v0"``) or a scene name (``"gusts"``), wherever it is installed;
    ``ValueError`` naming the task when none ships for it."""
    from eelenv.tasks import LADDER, SCENES, rung_of

    if not isinstance(task, str):
        raise ValueError(f"task must be a ladder id or a scene name, got {task!r}")
    scene = task if task in SCENES else rung_of(task).scene
    path = shipped_policy_path(scene)
    if not path.exists():
        shipped = [r.id for r in LADDER if shipped_policy_path(r.scene).exists()]
        raise ValueError(f"task: no learned policy ships for {task!r}; tasks with one: "
                         f"{shipped}")
    return path


def shipped_model(task: str, *, device: str = "cpu") -> Any:
    """The learned policy shipped for ``task`` (a ladder id or a scene name) as its SB3
    model (PPO, SAC, TD3, TQC or RecurrentPPO), acting on the raw observations of
    ``gym.make(task)`` (its normalisation is folded into the weights), ready for
    ``model.predict`` and ``stable_baselines3.common.evaluation.evaluate_policy``.

    Loaded by :func:`load_policy`: nothing in the file is unpickled, and the zip must
    match the SHA-256 its sidecar holds. The file itself is :func:`shipped_model_path`.
    """
    pol = load_policy(shipped_model_path(task), device=device)
    if pol.mean is not None:  # every shipped policy has its normalisation folded in
        raise ValueError(f"task: the policy shipped for {task!r} normalises its "
                         "observations outside the model; load it with load_policy")
    return pol.model


def shipped_algo(path: str | Path) -> str:
    """The algorithm of a policy file, from its sidecar (PPO without one)."""
    from eelenv.io import read_npz

    side = existing_sidecar(path)
    return str(read_npz(side)["algo"]) if side.exists() else "ppo"
