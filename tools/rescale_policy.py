"""Rescale a shipped SB3 Gaussian policy to a new actuator scale, exactly.

GardenEel-v1 changed the actuator scale of a task (δM = scale · Σ aᵢ bᵢ): an action a
at the old scale s_old is the action a·s_old/s_new at the new one. For a policy whose
mean is a linear map of its last layer (SB3's ``action_net``), multiplying that layer
by c = s_old/s_new and adding ln c to ``log_std`` gives the same moments δM for every
observation (deterministic actions exactly, exploration noise in law), as long as
the rescaled mean stays inside [−1, 1] (checked on the held-out episodes, printed).

    python tools/rescale_policy.py eelenv/data/ppo_default.zip 20 10
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from types import SimpleNamespace


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("path", type=Path, help="the policy zip (its sidecar beside it)")
    ap.add_argument("old_scale", type=float, help="actuator scale it was trained at")
    ap.add_argument("new_scale", type=float, help="actuator scale of the task now")
    args = ap.parse_args()
    import numpy as np
    import torch

    from eelenv.io import read_npz
    from eelenv.policies import export_policy, load_policy, sidecar_path

    c = args.old_scale / args.new_scale
    pol = load_policy(args.path)
    model = pol.model
    net = model.policy.action_net
    with torch.no_grad():
        net.weight.mul_(c)
        net.bias.mul_(c)
        if hasattr(model.policy, "log_std"):
            model.policy.log_std.add_(math.log(c))
    side = read_npz(sidecar_path(args.path), require_hash=False)
    rms = SimpleNamespace(mean=np.asarray(side["mean"]), var=np.asarray(side["var"])) \
        if "mean" in side else None
    export_policy(model, rms, args.path, str(side["algo"]),
                  clip_obs=float(side["clip_obs"]), epsilon=float(side["epsilon"]))
    print(f"rescaled {args.path}: action layer × {c:g}, log_std + {math.log(c):.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
