"""Observation normalisation folded into a policy's first layers, so that a model
predicts on raw observations without a sidecar's statistics."""

from __future__ import annotations

import io
import math
import zipfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .files import existing_sidecar, load_policy, sidecar_path
from .loading import ALGOS


def _first_linear(seq: Any) -> Any:
    """The first ``nn.Linear`` of a ``nn.Sequential`` (None when it has none)."""
    import torch.nn as nn

    return next((m for m in seq if isinstance(m, nn.Linear)), None)


def input_layers(model: Any, algo: str) -> list[Any]:
    """The layers of ``model`` that read the observation: ``nn.Linear`` (the
    observation is their first ``obs_dim`` inputs; a critic's next inputs are the
    action) or ``nn.LSTM``. Every feature extractor must be SB3's
    ``FlattenExtractor`` (the observation passed on unchanged), else ``ValueError``."""
    import torch
    from stable_baselines3.common.torch_layers import FlattenExtractor

    p = model.policy
    for name, m in p.named_modules():
        if name.endswith("features_extractor") and not isinstance(m, FlattenExtractor):
            raise ValueError(f"{name} is {type(m).__name__}; only FlattenExtractor "
                             f"policies can have their normalisation folded")
    if algo == "ppo":
        ex = p.mlp_extractor
        return [_first_linear(ex.policy_net) or p.action_net,
                _first_linear(ex.value_net) or p.value_net]
    if algo == "recurrentppo":
        return [m for m in (p.lstm_actor, p.lstm_critic, p.critic) if m is not None]
    sde = getattr(p, "use_sde", False) or getattr(getattr(p, "actor", None), "use_sde", False)
    if sde and algo in ("ppo", "sac", "tqc") and not (
            _first_linear(p.mlp_extractor.policy_net) if algo == "ppo"
            else _first_linear(p.actor.latent_pi)):
        raise ValueError(f"a {algo} policy with gSDE and no hidden actor layer: its noise "
                         f"features are the observation itself, which folding would change")
    if algo in ("sac", "tqc"):
        a = p.actor
        first = _first_linear(a.latent_pi)
        layers = [first] if first is not None else [_first_linear(a.mu) if isinstance(
            a.mu, torch.nn.Sequential) else a.mu, a.log_std]
    elif algo == "td3":
        layers = [_first_linear(p.actor.mu), _first_linear(p.actor_target.mu)]
    else:
        raise ValueError(f"algo must be one of {ALGOS}, got {algo!r}")
    for critic in (p.critic, p.critic_target):
        layers += [_first_linear(q) for q in critic.q_networks]
    return layers


def fold_normalization(model: Any, algo: str, mean: np.ndarray, var: np.ndarray,
                       epsilon: float = 1e-8) -> None:
    """Fold VecNormalize's ``z = (obs − μ)/σ``, σ = sqrt(var + ε), into the layers that
    read the observation (:func:`input_layers`), in place: for each, on its first
    ``obs_dim`` input columns, ``W ← W/σ`` and ``b ← b − W μ/σ`` (an LSTM's input
    weights and input bias alike). The model then acts on raw observations as it
    acted on normalised ones, except where VecNormalize's clip (|z| ≤ clip_obs)
    would have bound, which folding cannot reproduce (count those steps).
    """
    import torch

    mean = np.asarray(mean, dtype=np.float64)
    std = np.sqrt(np.asarray(var, dtype=np.float64) + epsilon)
    d = mean.shape[0]
    if mean.shape != (d,) or std.shape != (d,) or not (np.isfinite(mean).all()
                                                       and np.isfinite(std).all()):
        raise ValueError(f"mean and var must be finite arrays of one shape, got "
                         f"{mean.shape} and {std.shape}")
    k = int(np.prod(model.action_space.shape))
    with torch.no_grad():
        for layer in input_layers(model, algo):
            pairs = ([(layer.weight_ih_l0, layer.bias_ih_l0)] if isinstance(
                layer, torch.nn.LSTM) else [(layer.weight, layer.bias)])
            for W, b in pairs:
                if W.shape[1] not in (d, d + k):  # an actor's or a critic's (obs, action)
                    raise ValueError(f"mean: {d} statistics, but a layer reading the "
                                     f"observation has {W.shape[1]} inputs (observation "
                                     f"{d}, or {d + k} with the action)")
                s = torch.as_tensor(std, dtype=W.dtype)
                m = torch.as_tensor(mean, dtype=W.dtype)
                Wo = W[:, :d] / s
                b -= Wo @ m
                W[:, :d] = Wo


def replace_policy_state(zip_bytes: bytes, state_dict: Mapping[str, Any],
                         label: str = "model") -> bytes:
    """An SB3 zip with its ``policy.pth`` replaced by ``state_dict`` (``torch.save``);
    every other entry, SB3's ``data`` included, copied byte for byte, so stock
    ``Algo.load`` still reads it."""
    import torch

    with zipfile.ZipFile(io.BytesIO(zip_bytes)) as z:
        entries = {info.filename: z.read(info) for info in z.infolist()}
    if "policy.pth" not in entries:
        raise ValueError(f"{label}: no policy.pth in the zip")
    buf = io.BytesIO()
    torch.save(dict(state_dict), buf)
    entries["policy.pth"] = buf.getvalue()
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w", zipfile.ZIP_DEFLATED) as z:
        for name, payload in entries.items():
            z.writestr(name, payload)
    return out.getvalue()


def fold_policy_file(src: str | Path, dst: str | Path) -> Path:
    """Write ``dst``: the policy ``src`` (with its sidecar, :func:`export_policy`) with
    the observation normalisation folded into its weights, so that stock SB3 loads it
    and acts on the env's raw observations (``PPO.load(dst)``, ``SAC.load(dst)``, …).

    Only ``policy.pth`` in the zip is rewritten; every other entry is copied byte for
    byte. The new sidecar names the algorithm, holds the zip's SHA-256, no statistics
    (nothing left to apply) and ``folded_clip_obs``, the clip that no longer applies.
    """

    from eelenv.io import atomic_write_bytes, atomic_write_npz, read_npz, sha256_hex

    src, dst = Path(src), Path(dst)
    if dst.suffix != ".zip":
        raise ValueError(f"dst must end in .zip, got {dst}")
    pol = load_policy(src)
    if pol.mean is None:
        raise ValueError(f"{src}: its sidecar holds no observation statistics to fold")
    side = read_npz(existing_sidecar(src))
    algo = str(side["algo"])
    fold_normalization(pol.model, algo, pol.mean, np.asarray(side["var"]),
                       float(side["epsilon"]))
    payload = replace_policy_state(src.read_bytes(), pol.model.policy.state_dict(),
                                   label=str(src))
    atomic_write_bytes(dst, payload)
    atomic_write_npz(sidecar_path(dst), {
        "algo": np.array(algo), "epsilon": np.array(float(side["epsilon"])),
        "clip_obs": np.array(math.inf), "folded_clip_obs": np.array(float(side["clip_obs"])),
        "sha256": np.array(sha256_hex(payload))})
    return dst
