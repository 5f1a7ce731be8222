"""Rescale a shipped SB3 Gaussian policy to a new actuator scale.

GardenEel-v1 changed the actuator scale of a task (δM = scale · Σ aᵢ bᵢ): an action a
at the old scale s_old is the action a·s_old/s_new at the new one. For a policy whose
mean is a linear map of its last layer (SB3's ``action_net``), multiplying that layer
by c = s_old/s_new and adding ln c to ``log_std`` gives the same moments δM for every
observation, except where the rescaled mean leaves [−1, 1] and is clipped (the
policy asked for more moment than the new actuators give): the tool counts those
steps on the held-out episodes and prints them.

Only ``policy.pth`` inside the zip is rewritten (loaded with
``torch.load(weights_only=True)``); every other entry, SB3's ``data`` with its
schedules included, is copied byte for byte, so the zip still loads and trains
with stock ``PPO.load``. The sidecar's SHA-256 is updated.

    python tools/rescale_policy.py SRC.zip DST.zip OLD_SCALE NEW_SCALE --scene NAME
"""

from __future__ import annotations

import argparse
import io
import math
import zipfile
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("src", type=Path, help="the policy zip (its sidecar beside it)")
    ap.add_argument("dst", type=Path, help="where to write the rescaled zip and sidecar")
    ap.add_argument("old_scale", type=float, help="actuator scale it was trained at")
    ap.add_argument("new_scale", type=float, help="actuator scale of the task now")
    ap.add_argument("--scene", required=True, help="the named task, for the clipping count")
    args = ap.parse_args()
    import numpy as np
    import torch

    from eelenv.io import atomic_write_bytes, atomic_write_npz, read_npz, sha256_hex
    from eelenv.policies import existing_sidecar, replace_policy_state, sidecar_path

    c = args.old_scale / args.new_scale
    src_bytes = args.src.read_bytes()
    with zipfile.ZipFile(io.BytesIO(src_bytes)) as z:
        sd = torch.load(io.BytesIO(z.read("policy.pth")), weights_only=True)
    sd["action_net.weight"] = sd["action_net.weight"] * c
    sd["action_net.bias"] = sd["action_net.bias"] * c
    if "log_std" in sd:
        sd["log_std"] = sd["log_std"] + math.log(c)
    payload = replace_policy_state(src_bytes, sd, label=str(args.src))
    atomic_write_bytes(args.dst, payload)
    side = dict(read_npz(existing_sidecar(args.src), require_hash=False))
    side["sha256"] = np.array(sha256_hex(payload))
    atomic_write_npz(sidecar_path(args.dst), side)
    print(f"rescaled {args.src} → {args.dst}: action layer × {c:g}, log_std + {math.log(c):.4f}")

    from eelenv.baselines.scoring import DEFAULT_SEEDS
    from eelenv.envs.vector import GardenEelVectorEnv
    from eelenv.policies import load_policy
    from eelenv.tasks import scene_of

    pol = load_policy(args.dst)
    env = GardenEelVectorEnv(num_envs=len(DEFAULT_SEEDS), scene=scene_of(args.scene))
    obs, _ = env.reset(seed=list(DEFAULT_SEEDS))
    clipped = total = 0
    peak = 0.0
    live = np.ones(len(DEFAULT_SEEDS), bool)
    for _ in range(env.scene.horizon):
        with torch.no_grad():
            z = torch.as_tensor(pol.normalize(obs))
            mean = pol.model.policy.get_distribution(z).distribution.mean.numpy()
        m = np.abs(mean[live]).max(axis=1)
        clipped += int((m > 1.0).sum())
        total += int(live.sum())
        peak = max(peak, float(m.max()) if m.size else 0.0)
        obs, _, term, trunc, _ = env.step(np.clip(mean, -1, 1))
        live &= ~(term | trunc)
        if not live.any():
            break
    print(f"held-out episodes: the rescaled mean leaves [−1, 1] on {clipped} of {total} "
          f"steps ({100 * clipped / max(total, 1):.3f} %, max |mean| {peak:.3f}); clipped there")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
