"""Speed of ``GardenEel-v0``, as ratios against references measured in the same run.

    python -m eelenv.bench.env [--quick]

Goals (issue 4): the linear env through ``gym.make`` at least as fast as
``CartPole-v1`` (ratio ≥ 1), the batched env at 1024 copies at ≥ 50 % of the raw
batched matrix-product rate, ``gym.make`` of the default scene under 50 ms (in a
fresh interpreter, imports of gymnasium and eelenv excluded; and warm), the
nonlinear mode within 5× of the linear one.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from typing import Any

import numpy as np

__all__ = ["main", "measure"]

#: A scene that never ends early (no flow, no start perturbation): the step's own cost.
QUIET = {"flow_amplitude": 0.0, "init_amplitude": 0.0}


def _rate(env: Any, actions: np.ndarray, steps: int, seed: int = 0) -> float:
    """Steps per second of a single env, resetting when an episode ends."""
    env.reset(seed=seed)
    step = env.step
    m = len(actions)
    t0 = time.perf_counter()
    for i in range(steps):
        _, _, term, trunc, _ = step(actions[i % m])
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def _small_actions(k: int, m: int = 1024) -> np.ndarray:
    # Small actions keep the posture for whole episodes, so the rate is the step's.
    return (0.01 * np.random.default_rng(0).uniform(-1, 1, (m, k))).astype(np.float32)


def _make_time_fresh() -> float:
    code = ("import time, gymnasium as gym, eelenv\n"
            "from eelenv.envs import register_envs\nregister_envs()\n"
            "t = time.perf_counter(); gym.make('GardenEel-v0')\n"
            "print(time.perf_counter() - t)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    return float(out.stdout.strip().splitlines()[-1])


def measure(quick: bool = False) -> dict[str, float]:
    """Measure everything in this process; returns rates, times and ratios."""
    import gymnasium as gym

    from ..envs import register_envs

    register_envs()
    steps = 20_000 if quick else 200_000
    res: dict[str, float] = {}

    cart = gym.make("CartPole-v1")
    cart_actions = np.random.default_rng(0).integers(0, 2, 1024)
    eel = gym.make("GardenEel-v0")
    acts = _small_actions(eel.action_space.shape[0])
    steady = gym.make("GardenEel-v0", **QUIET)
    nl = gym.make("GardenEel-v0", dynamics="nonlinear")
    # Interleave the measurements so that load on the machine hits all alike.
    rc, re, rs, rn = [], [], [], []
    for _ in range(3):
        rc.append(_rate(cart, cart_actions, steps))
        re.append(_rate(eel, acts, steps))
        rs.append(_rate(steady, 0.0 * acts, steps))
        rn.append(_rate(nl, acts, steps // 4))
    res["cartpole_steps_per_s"] = max(rc)
    res["eel_linear_steps_per_s"] = max(re)
    res["eel_linear_steady_steps_per_s"] = max(rs)
    res["eel_nonlinear_steps_per_s"] = max(rn)
    res["ratio_eel_vs_cartpole"] = res["eel_linear_steps_per_s"] / res["cartpole_steps_per_s"]
    res["ratio_eel_steady_vs_cartpole"] = (res["eel_linear_steady_steps_per_s"]
                                           / res["cartpole_steps_per_s"])
    res["ratio_nonlinear_vs_linear"] = (res["eel_linear_steps_per_s"]
                                        / res["eel_nonlinear_steps_per_s"])

    # Batched env against the raw product with the same matrix and batch (both
    # orientations; the faster is the reference), and against the bare state
    # propagation δθ₊ = [E | G_a | g_f] [δθ; a; d] for transparency.
    N = 1024
    bsteps = 200 if quick else 2000
    task = None
    for name, kwargs in (("batched", {}), ("batched_steady", QUIET)):
        venv = gym.make_vec("GardenEel-v0", num_envs=N, **kwargs)
        venv.reset(seed=0)
        task = venv.unwrapped.task
        # The steady scene holds the (unstable) base only with exactly zero action.
        scale = 0.0 if kwargs else 0.01
        bact = (scale * np.random.default_rng(1).uniform(-1, 1, (8, N, task.k))
                ).astype(np.float32)
        rv = []
        for _ in range(3):
            t0 = time.perf_counter()
            for i in range(bsteps):
                venv.step(bact[i % 8])
            rv.append(bsteps / (time.perf_counter() - t0))
        res[f"{name}_steps_per_s"] = max(rv) * N
    assert task is not None and task.step_matrix_T is not None
    T = task.step_matrix_T
    Tr = np.ascontiguousarray(T.T)
    rng = np.random.default_rng(0)
    W = rng.standard_normal((N, T.shape[0]))
    Wt = np.ascontiguousarray(W.T)
    S = np.ascontiguousarray(Tr[:task.n, :task.n + task.k + 1])
    Ws = np.ascontiguousarray(Wt[:task.n + task.k + 1])
    rates: dict[str, list[float]] = {"full": [], "state": []}
    for _ in range(3):
        for label, f in (("full", lambda: W @ T), ("full", lambda: Tr @ Wt),
                         ("state", lambda: S @ Ws)):
            t0 = time.perf_counter()
            for _ in range(bsteps):
                f()
            rates[label].append(bsteps / (time.perf_counter() - t0))
    res["raw_matmul_rows_per_s"] = max(rates["full"]) * N
    res["raw_state_matmul_rows_per_s"] = max(rates["state"]) * N
    for name in ("batched", "batched_steady"):
        res[f"ratio_{name}_vs_matmul"] = (res[f"{name}_steps_per_s"]
                                          / res["raw_matmul_rows_per_s"])
    res["ratio_batched_steady_vs_state_matmul"] = (res["batched_steady_steps_per_s"]
                                                   / res["raw_state_matmul_rows_per_s"])
    res["ratio_batched_vs_cartpole"] = res["batched_steps_per_s"] / res["cartpole_steps_per_s"]

    t0 = time.perf_counter()
    gym.make("GardenEel-v0")
    res["make_default_warm_ms"] = 1e3 * (time.perf_counter() - t0)
    res["make_default_fresh_ms"] = 1e3 * _make_time_fresh()
    return res


def main(quick: bool = False) -> dict[str, float]:
    """Print the measurements and the goals met; returns them."""
    import os

    threads = os.environ.get("OPENBLAS_NUM_THREADS", "unset")
    print(f"OPENBLAS_NUM_THREADS={threads} (on a shared machine, 1 is faster for the "
          "small products here); load average {:.2f}".format(os.getloadavg()[0]))
    res = measure(quick)
    goals = {
        "ratio_eel_vs_cartpole": ("≥", 1.0),
        "ratio_eel_steady_vs_cartpole": ("≥", 1.0),
        "ratio_batched_vs_matmul": ("≥", 0.5),
        "ratio_batched_steady_vs_matmul": ("≥", 0.5),
        "make_default_fresh_ms": ("<", 50.0),
        "ratio_nonlinear_vs_linear": ("≤", 5.0),
    }
    for k, v in res.items():
        line = f"{k:32s} {v:14.4g}"
        if k in goals:
            op, target = goals[k]
            ok = v >= target if op == "≥" else v < target if op == "<" else v <= target
            line += f"   goal {op} {target:g}: {'met' if ok else 'NOT met'}"
        print(line)
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
