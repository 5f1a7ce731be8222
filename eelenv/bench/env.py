"""Speed of ``GardenEel-v1`` and of every rung of the task ladder, as ratios against
references measured in the same run.

    python -m eelenv.bench.env [--quick]

Goals: the linear env through ``gym.make`` at least as fast as
``CartPole-v1`` (ratio ≥ 1), the batched env at 1024 copies at ≥ 50 % of the raw
batched matrix-product rate, ``gym.make`` of the default scene under 50 ms (in a
fresh interpreter, imports of gymnasium and eelenv excluded; and warm), the
nonlinear mode within 5× of the linear one.

Two workloads each: the default scene under small actions, where the uncontrolled
(unstable) posture is lost in about 8 steps, so an episode starts every 8 steps
("reset-heavy", the early phase of training); and a scene without flow or start
perturbation under zero action, where no episode ends early ("steady": the step
alone, with a reset at the 400-step horizon).

Every ratio is the median over short rounds of the ratio measured within a round
(each round times every contestant back to back), and every rate the median over
rounds: the load on a shared machine drifts over seconds.

Three batched references, all 1024 copies by columns into a preallocated output:
the issue's 64×64 product (``raw_matmul64``, the goal), the env's own step matrix
(``raw_own_matmul``: the same product the env does, so the ratio is the cost of
everything around it) and the bare state propagation (``raw_state_matmul``).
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


def _rate(env: Any, actions: np.ndarray, steps: int, seed: int | None = 0) -> float:
    """Steps per second of a single env, resetting when an episode ends (seeded only
    if ``seed`` is given: a run seeds once)."""
    env.reset(seed=seed)
    step = env.step
    m = len(actions)
    t0 = time.perf_counter()
    for i in range(steps):
        _, _, term, trunc, _ = step(actions[i % m])
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def _vector_rate(venv: Any, actions: np.ndarray, steps: int) -> float:
    """Env-steps per second of a vector env (it resets the copies that end)."""
    N = actions.shape[1]
    t0 = time.perf_counter()
    for i in range(steps):
        venv.step(actions[i % len(actions)])
    return N * steps / (time.perf_counter() - t0)


def _small_actions(k: int, m: int = 1024) -> np.ndarray:
    # Small random actions: the flow still ends an episode in about 8 steps.
    return (0.01 * np.random.default_rng(0).uniform(-1, 1, (m, k))).astype(np.float32)


def _make_time_fresh() -> float:
    code = ("import time, gymnasium as gym, eelenv\n"
            "from eelenv.envs import register_envs\nregister_envs()\n"
            "t = time.perf_counter(); gym.make('GardenEel-v1')\n"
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

    # Many short rounds, each timing every contestant back to back: a ratio is the
    # median over rounds of the ratio within a round, so that load on the machine,
    # which drifts over seconds, hits both sides of a ratio alike.
    rounds = 10 if quick else 40
    single = _single_contestants(gym, steps // rounds)
    srates: dict[str, list[float]] = {k: [] for k in single}
    for r in range(rounds):
        for name, (env, a, count) in single.items():
            srates[name].append(_rate(env, a, count, seed=0 if r == 0 else None))
    for name, r in srates.items():
        res[f"{name}_steps_per_s"] = float(np.median(r))

    def ratio(num: list[float], den: list[float]) -> float:
        return float(np.median(np.asarray(num) / np.asarray(den)))

    res["ratio_eel_vs_cartpole"] = ratio(srates["eel_linear"], srates["cartpole"])
    res["ratio_eel_steady_vs_cartpole"] = ratio(srates["eel_linear_steady"],
                                                srates["cartpole"])
    res["ratio_nonlinear_vs_linear"] = ratio(srates["eel_linear"], srates["eel_nonlinear"])

    # Batched env against raw products over the same batch (see the module docstring).
    N = 1024
    bsteps = (200 if quick else 4000) // rounds
    venvs, bacts, products = _batched_contestants(gym, N)
    rates: dict[str, list[float]] = {k: [] for k in (*venvs, *products)}
    for _ in range(rounds):
        for name, venv in venvs.items():
            rates[name].append(_vector_rate(venv, bacts[name], bsteps))
        for name, (A, B) in products.items():
            out = np.empty((A.shape[0], N))
            t0 = time.perf_counter()
            for _ in range(bsteps):
                np.dot(A, B, out=out)
            rates[name].append(N * bsteps / (time.perf_counter() - t0))
    for name, r in rates.items():
        res[f"{name}_steps_per_s"] = float(np.median(r))
    for name in venvs:
        for ref in products:
            res[f"ratio_{name}_vs_{ref[4:]}"] = ratio(rates[name], rates[ref])
    res["ratio_batched_vs_cartpole"] = res["batched_steps_per_s"] / res["cartpole_steps_per_s"]
    res["rounds"] = rounds

    t0 = time.perf_counter()
    gym.make("GardenEel-v1")
    res["make_default_warm_ms"] = 1e3 * (time.perf_counter() - t0)
    # the median of three fresh interpreters: one alone read 22–86 ms on this machine
    # (the first process after other work pays the disk cache)
    res["make_default_fresh_ms"] = 1e3 * float(np.median([_make_time_fresh()
                                                          for _ in range(3)]))
    return res


def _single_contestants(gym: Any, per: int) -> dict[str, tuple[Any, np.ndarray, int]]:
    """:func:`measure`'s single envs, each with its actions and its steps per round."""
    cart = gym.make("CartPole-v1")
    cart_actions = np.random.default_rng(0).integers(0, 2, 1024)
    eel = gym.make("GardenEel-v1")
    acts = _small_actions(eel.action_space.shape[0])
    steady = gym.make("GardenEel-v1", **QUIET)
    nl = gym.make("GardenEel-v1", dynamics="nonlinear")
    return {"cartpole": (cart, cart_actions, per), "eel_linear": (eel, acts, per),
            "eel_linear_steady": (steady, 0.0 * acts, per),
            "eel_nonlinear": (nl, acts, max(per // 4, 1))}


def _batched_contestants(gym: Any, N: int
                         ) -> tuple[dict[str, Any], dict[str, np.ndarray], dict[str, Any]]:
    """:func:`measure`'s batched envs (reset) with their actions, and the raw products."""
    venvs, bacts = {}, {}
    for name, kwargs in (("batched", {}), ("batched_steady", QUIET)):
        venvs[name] = gym.make_vec("GardenEel-v1", num_envs=N, **kwargs)
        venvs[name].reset(seed=0)
        task = venvs[name].unwrapped.task
        # The steady scene holds the (unstable) base only with exactly zero action.
        scale = 0.0 if kwargs else 0.01
        bacts[name] = (scale * np.random.default_rng(1).uniform(-1, 1, (8, N, task.k))
                       ).astype(np.float32)
    lay = task.batch_layout
    # The rows the batched env computes (it skips the zero slot rows), as one product.
    M = np.ascontiguousarray(np.vstack([lay.state_rows, lay.readout_rows]))
    rng = np.random.default_rng(0)
    products = {
        "raw_matmul64": (rng.standard_normal((64, 64)), rng.standard_normal((64, N))),
        "raw_own_matmul": (M, rng.standard_normal((M.shape[1], N))),
        "raw_state_matmul": (lay.state_rows,
                             rng.standard_normal((M.shape[1], N))),
    }
    return venvs, bacts, products


def measure_ladder(quick: bool = False) -> dict[str, float]:
    """Each rung of the task ladder (:data:`eelenv.tasks.LADDER`) against the same
    references in one run: its single env against ``CartPole-v1`` and against the
    linear ``GardenEel-v1`` (the nonlinear rungs' goal: within 5×), and its batched
    env (1024 copies) against the raw 64×64 product. Small random actions, as above."""
    import gymnasium as gym

    from ..envs import register_envs
    from ..tasks import LADDER

    register_envs()
    rounds = 6 if quick else 20
    per = (20_000 if quick else 100_000) // rounds
    cart = gym.make("CartPole-v1")
    cart_actions = np.random.default_rng(0).integers(0, 2, 1024)
    base = gym.make("GardenEel-v1")
    envs = {r.scene: gym.make(r.id) for r in LADDER}
    acts = {name: _small_actions(e.action_space.shape[0]) for name, e in envs.items()}
    count = {name: per // 4 if e.unwrapped.scene.dynamics == "nonlinear" else per
             for name, e in envs.items()}
    rates: dict[str, list[float]] = {k: [] for k in ("cartpole", "base", *envs)}
    for r in range(rounds):
        seed = 0 if r == 0 else None
        rates["cartpole"].append(_rate(cart, cart_actions, per, seed=seed))
        rates["base"].append(_rate(base, acts["default"], per, seed=seed))
        for name, env in envs.items():
            rates[name].append(_rate(env, acts[name], count[name], seed=seed))

    def ratio(num: str, den: str) -> float:
        return float(np.median(np.asarray(rates[num]) / np.asarray(rates[den])))

    res: dict[str, float] = {}
    N = 1024
    A64 = np.random.default_rng(0).standard_normal((64, 64))
    B64 = np.random.default_rng(1).standard_normal((64, N))
    out = np.empty((64, N))
    for rung in LADDER:
        name = rung.scene
        res[f"rung_{name}_single_vs_cartpole"] = ratio(name, "cartpole")
        res[f"rung_{name}_slowdown_vs_linear"] = ratio("base", name)
        venv = gym.make_vec(rung.id, num_envs=N)
        venv.reset(seed=0)
        k = venv.unwrapped.task.k
        bacts = (0.01 * np.random.default_rng(2).uniform(-1, 1, (8, N, k))).astype(np.float32)
        bsteps = max((40 if quick else 200) // (4 if count[name] < per else 1), 5)
        b, m = [], []
        for _ in range(3 if quick else 5):
            b.append(_vector_rate(venv, bacts, bsteps))
            t0 = time.perf_counter()
            for _ in range(bsteps):
                np.dot(A64, B64, out=out)
            m.append(N * bsteps / (time.perf_counter() - t0))
        res[f"rung_{name}_batched_vs_matmul64"] = float(np.median(np.asarray(b) / np.asarray(m)))
        venv.close()
    return res


#: Batch sizes of the batch-size table: one env through gym.make, then
#: gym.make_vec copies.
BATCH_SIZES = (1, 16, 64, 256, 1024)


def measure_batch_sizes(quick: bool = False) -> tuple[dict[str, dict[int, float]],
                                                      dict[str, float]]:
    """Env-steps/s of GardenEel-v1 and of each nonlinear rung, one env and
    :data:`BATCH_SIZES` copies, under actions 0.1·uniform with episodes reset as they
    end; each round times every cell back to back and a cell is its median over rounds.

    Also two bounds on a nonlinear rung's rate on this workload, from s, the sub-steps
    of the accepted steps per env-step of the 1024 copies (the propagator's
    ``accepted_substeps``: what error control requires of this env's definition; the
    rejected levels' work is left out), and from this run's machine: every sub-step
    evaluates the remainder's cos θ at 2(n + 1) nodes (two stages), so no
    implementation with this machine's cosine steps faster than 1/(s·2(n + 1)·t_cos),
    t_cos NumPy's cosine per element over a long array; and the two folded products
    of a sub-step are m(2m + 2) + m² + 2m² multiply-adds per column (m = n + 1, the
    zero and identity blocks left out), so none is faster than a 512² product's flop
    rate over twice that times s."""
    import gymnasium as gym

    from ..envs import register_envs
    from .common import nonlinear_rung_ids

    register_envs()
    ids = ["GardenEel-v1", *nonlinear_rung_ids()]
    rounds = 2 if quick else 5
    budget = 2_000 if quick else 20_000  # env-steps per cell and round
    rates: dict[str, dict[int, list[float]]] = {i: {N: [] for N in BATCH_SIZES} for i in ids}
    envs: dict[tuple[str, int], Any] = {}
    for i in ids:
        for N in BATCH_SIZES:
            env = gym.make(i) if N == 1 else gym.make_vec(i, num_envs=N)
            env.reset(seed=0)
            k = (env.action_space.shape[0] if N == 1 else env.unwrapped.task.k)
            shape = (1024, k) if N == 1 else (8, N, k)
            acts = (0.1 * np.random.default_rng(N).uniform(-1, 1, shape)).astype(np.float32)
            envs[i, N] = (env, acts)
            if N > 1:
                _vector_rate(env, acts, 2)  # warm-up: kernels compiled, buffers built
            else:
                _rate(env, acts, 50)
    work = {i: [0, 0] for i in ids}  # accepted sub-steps, env-steps (1024 copies)
    for _ in range(rounds):
        for (i, N), (env, acts) in envs.items():
            steps = max(budget // N, 4)
            if i != "GardenEel-v1":
                steps = max(steps // 4, 2)
            P = env.unwrapped.task.propagator
            before = P.accepted_substeps if P is not None else 0
            rate = (_rate(env, acts, steps, seed=None) if N == 1
                    else _vector_rate(env, acts, steps))
            rates[i][N].append(rate)
            if P is not None and N == BATCH_SIZES[-1]:  # error control's accepted work
                work[i][0] += P.accepted_substeps - before
                work[i][1] += N * steps
    props = {i: envs[i, 1][0].unwrapped.task.propagator for i in ids[1:]}
    for env, _ in envs.values():
        env.close()
    table = {i: {N: float(np.median(v)) for N, v in row.items()} for i, row in rates.items()}
    # the machine: NumPy's cosine per element and a large product's flop rate
    x = np.random.default_rng(0).uniform(-3, 3, 1 << 16)
    y = np.empty_like(x)
    A = np.random.default_rng(1).standard_normal((512, 512))
    C = np.empty_like(A)
    tc, tf = [], []
    for _ in range(5):
        t0 = time.perf_counter()
        np.cos(x, out=y)
        tc.append((time.perf_counter() - t0) / x.size)
        t0 = time.perf_counter()
        np.dot(A, A, out=C)
        tf.append(2 * 512**3 / (time.perf_counter() - t0))
    t_cos, flops = float(np.median(tc)), float(np.median(tf))
    bounds: dict[str, float] = {"t_cos_ns": 1e9 * t_cos, "gflops": flops / 1e9}
    for i, P in props.items():
        m = P.n + 1
        macs = m * (2 * m + 2) + m * m + m * 2 * m  # S1 (its r-rows: m), S2 (no identity)
        sub = work[i][0] / work[i][1]
        bounds[f"{i}_substeps"] = sub
        bounds[f"{i}_cos_bound"] = 1.0 / (sub * 2 * m * t_cos)
        bounds[f"{i}_flop_bound"] = flops / (2 * macs * sub)
    return table, bounds


def batch_sizes_markdown(table: dict[str, dict[int, float]], bounds: dict[str, float]) -> str:
    """The batch-size table with its goals marked: at 1024 copies a nonlinear rung ≥ 0.3
    of GardenEel-v1's rate, every batch of 16 or more ≥ 2× its single env."""
    def k(v: float) -> str:
        return f"{v / 1e6:.2f}M" if v >= 1e6 else f"{v / 1e3:.0f}k"

    lin = table["GardenEel-v1"][BATCH_SIZES[-1]]
    lines = [f"env-steps/s (t_cos {bounds['t_cos_ns']:.1f} ns, products "
             f"{bounds['gflops']:.1f} GFLOP/s)", "",
             "| id | single | " + " | ".join(f"batched {N}" for N in BATCH_SIZES[1:])
             + " | 1024 / linear (goal ≥ 0.3) | bound: cos, flops | batched ≥ 2× single |",
             "|---|" + "---|" * (len(BATCH_SIZES) + 3)]
    for i, row in table.items():
        cells = " | ".join(k(row[N]) for N in BATCH_SIZES)
        if i == "GardenEel-v1":
            lines.append(f"| {i} (linear) | {cells} | | | |")
            continue
        r = row[BATCH_SIZES[-1]] / lin
        cb, fb = bounds[f"{i}_cos_bound"] / lin, bounds[f"{i}_flop_bound"] / lin
        worst = min(row[N] for N in BATCH_SIZES[1:]) / row[1]
        s = bounds[f"{i}_substeps"]
        lines.append(f"| {i} | {cells} | {r:.3f} {'met' if r >= 0.3 else 'NOT met'} | "
                     f"{cb:.3f}, {fb:.3f} (s = {s:.1f}) | "
                     f"{worst:.2f}× {'met' if worst >= 2 else 'NOT met'} |")
    return "\n".join(lines)


def print_batch_sizes(table: dict[str, dict[int, float]], bounds: dict[str, float]) -> None:
    print("\n" + batch_sizes_markdown(table, bounds))


def goals() -> dict[str, tuple[str, float]]:
    """What each measured ratio must reach: key of :func:`main`'s report → (op, target)."""
    from ..tasks import LADDER, scene_of

    out = {
        "ratio_eel_vs_cartpole": ("≥", 1.0),
        "ratio_eel_steady_vs_cartpole": ("≥", 1.0),
        "ratio_batched_vs_matmul64": ("≥", 0.5),
        "ratio_batched_steady_vs_matmul64": ("≥", 0.5),
        "make_default_fresh_ms": ("<", 50.0),
        "ratio_nonlinear_vs_linear": ("≤", 5.0),
    }
    for rung in LADDER:  # linear rungs: GardenEel-v1's goals; nonlinear: within 5x of it
        if scene_of(rung.scene).dynamics == "linear":
            if rung.scene != "default":  # (GardenEel-v1 itself: the lines above)
                out[f"rung_{rung.scene}_single_vs_cartpole"] = ("≥", 1.0)
                out[f"rung_{rung.scene}_batched_vs_matmul64"] = ("≥", 0.5)
        else:
            out[f"rung_{rung.scene}_slowdown_vs_linear"] = ("≤", 5.0)
    # Gusts-v1: its error control at most 3x GardenEel-v1's step
    out["rung_gusts-v1_slowdown_vs_linear"] = ("≤", 3.0)
    return out


def met(value: float, op: str, target: float) -> bool:
    """Whether ``value`` reaches a goal (NaN reaches none)."""
    return value >= target if op == "≥" else value < target if op == "<" else value <= target


def _label(key: str) -> str:
    """What a goal's key measures, in words."""
    from ..tasks import LADDER

    fixed = {
        "ratio_eel_vs_cartpole": "single `GardenEel-v1` / CartPole-v1, small random actions",
        "ratio_eel_steady_vs_cartpole": "the same, no episode ending early (steady)",
        "ratio_batched_vs_matmul64": "1024 copies / a 64×64 product on 1024 columns",
        "ratio_batched_steady_vs_matmul64": "the same, steady",
        "make_default_fresh_ms": "`gym.make` of the default scene, fresh interpreter (ms)",
        "ratio_nonlinear_vs_linear": "nonlinear default scene's step / the linear one's",
    }
    if key in fixed:
        return fixed[key]
    ids = {r.scene: r.id for r in LADDER}
    for suffix, words in (("_single_vs_cartpole", "single / CartPole-v1"),
                          ("_batched_vs_matmul64", "1024 copies / the 64×64 product"),
                          ("_slowdown_vs_linear", "step / `GardenEel-v1`'s step")):
        if key.startswith("rung_") and key.endswith(suffix):
            scene = key[len("rung_"):-len(suffix)]
            return f"`{ids.get(scene, scene)}` {words}"
    return key


def markdown(report: dict[str, Any]) -> str:
    """The goals table and the batch-size table of a report written by :func:`main`
    (``eelenv bench env``), as published in docs/numerics.md."""
    rows = ["| measure | measured | goal | |", "|---|---|---|---|"]
    for key, (op, target) in goals().items():
        if key not in report:
            continue
        v = float(report[key])
        rows.append(f"| {_label(key)} | {v:.3g} | {op} {target:g} | "
                    f"{'met' if met(v, op, target) else 'NOT met'} |")
    ids = list(dict.fromkeys(k[:k.index("_x")] for k in report
                             if k.endswith("_steps_per_s") and "_x" in k))
    table = {i: {N: float(report[f"{i}_x{N}_steps_per_s"]) for N in BATCH_SIZES}
             for i in ids}
    return "\n".join(rows) + "\n\n" + batch_sizes_markdown(table, report)


def main(quick: bool = False) -> dict[str, float]:
    """Print the measurements and the goals met; returns them."""
    import os

    threads = os.environ.get("OPENBLAS_NUM_THREADS", "unset")
    print(f"OPENBLAS_NUM_THREADS={threads} (on a shared machine, 1 is faster for the "
          "small products here); load average {:.2f}".format(os.getloadavg()[0]))
    from ..dynamics.nonlinear import kernels

    k = kernels()  # what backend="auto", the envs' default, resolves to
    print("nonlinear mode, batches up to KERNEL_COLUMNS: backend " +
          (f"'numba' (numba {k.NUMBA_VERSION})" if k is not None
           else "'numpy' (numba not installed)"))
    res = measure(quick)
    res.update(measure_ladder(quick))
    targets = goals()
    for k, v in res.items():
        line = f"{k:40s} {v:14.4g}"
        if k in targets:
            op, target = targets[k]
            line += f"   goal {op} {target:g}: {'met' if met(v, op, target) else 'NOT met'}"
        print(line)
    table, bounds = measure_batch_sizes(quick)
    print_batch_sizes(table, bounds)
    res.update({f"{i}_x{N}_steps_per_s": v for i, row in table.items() for N, v in row.items()})
    res.update(bounds)
    print(json.dumps(res))
    return res


if __name__ == "__main__":
    main(quick="--quick" in sys.argv)
