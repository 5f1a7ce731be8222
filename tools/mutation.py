"""Operator mutation testing of the physics core, the envs and the baselines.

One mutant changes one operator on one source line of a group of packages
(``--group``): ``core`` is ``eelenv/posture``, ``eelenv/dynamics`` and ``eelenv/envs``
(``envs`` samples ``eelenv/envs`` alone, with the core's probe); ``baselines`` is
``baselines/`` (the controllers, the experts, the rollout and scores, the ceiling):

* arithmetic swapped: ``+ ↔ −``, ``* ↔ /`` (binary operators and ``+= −= *= /=``);
* comparisons negated (``< → >=``, ``<= → >``, ``> → <=``, ``>= → <``, ``== ↔ !=``)
  or with the boundary flipped (``< ↔ <=``, ``> ↔ >=``);
* boolean operators swapped: ``and ↔ or``.

Sites are found from the AST (so operators inside strings, comments, ``*args`` or a
unary minus are never mutated) and sampled with a seeded RNG. Each mutant runs in a
scratch copy of the checkout (the worktree is never edited), with the default
tests (``-m 'not slow'``) of the matching folder (``eelenv/posture/x.py`` →
``tests/posture``, likewise ``dynamics`` and ``envs``; ``baselines/…`` →
``tests/baselines``), ``-x`` and a timeout.

Classification of a mutant
--------------------------
killed
    pytest fails (a failing test, an error at import or collection).
timeout
    the tests exceed ``--timeout`` seconds (the process group is killed).
equivalent-looking
    the tests pass *and* a behaviour probe (:func:`probe`: solver outputs, the
    propagator matrices rebuilt from scratch, seeded single and batched env
    rollouts; for ``baselines``, :func:`probe_baselines`: scored episodes of each
    controller, their actions along a rollout, the filters' gains, the intervals)
    gives the same numbers as the unmutated code to a relative
    ``PROBE_RTOL`` = 1e-9 (the solvers' own tolerance), and the mutated line runs
    in the probe. Such a mutant changes nothing a user sees (e.g. an initial
    guess or a branch that only reorders identical work); it is not a test gap.
unexercised
    the tests pass and the mutated line never runs in the probe: behaviour unknown,
    reviewed by hand (neither counted as killed nor as equivalent until then).
survived
    the tests pass and the probe's numbers change: a gap in the tests.

The kill fraction is killed / (killed + survived + timeout); timeouts are counted as
not killed (a conservative choice: an infinite loop is also caught by CI timeouts).

Isolation: each mutant gets a fresh ``EELENV_CACHE`` holding only the cached *base
postures* of the unmutated code (solving them again costs minutes per mutant), so a
propagator is always rebuilt by the mutant's code. The shipped files in
``eelenv/data`` (default base posture and propagator) are used as they are: a
mutant of the solvers does not change what ``gym.make`` of the default scene loads.

Resumable: every result is appended to a JSON journal (``--journal``); a rerun with
the same seed skips mutants already in it. ``--budget`` stops after that many
seconds (so one run stays within a time slot); rerun to continue.

    python tools/mutation.py --count 40 --seed 15 --budget 540
    python tools/mutation.py --report                # summary of the journal
    python tools/mutation.py --group baselines --count 40 --seed 25 \
        --journal tools/mutation-results/baselines-seed25.json
"""

from __future__ import annotations

import argparse
import ast
import hashlib
import io
import json
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import tokenize
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GROUPS = {"core": ("eelenv/posture", "eelenv/dynamics", "eelenv/envs"),
          "envs": ("eelenv/envs",),  # the core's env code alone (the core's probe)
          "baselines": ("baselines", "baselines/ceiling")}
#: Top-level packages that the scratch copy holds inside ``eelenv/`` (as an install does).
NESTED = ("baselines", "training")
PROBE_RTOL = 1e-9

BINARY = {ast.Add: ("+", "-"), ast.Sub: ("-", "+"), ast.Mult: ("*", "/"), ast.Div: ("/", "*")}
AUG = {ast.Add: ("+=", "-="), ast.Sub: ("-=", "+="), ast.Mult: ("*=", "/="),
       ast.Div: ("/=", "*=")}
COMPARE = {ast.Lt: ("<", (">=", "<=")), ast.LtE: ("<=", (">", "<")),
           ast.Gt: (">", ("<=", ">=")), ast.GtE: (">=", ("<", ">")),
           ast.Eq: ("==", ("!=",)), ast.NotEq: ("!=", ("==",))}
BOOL = {ast.And: ("and", "or"), ast.Or: ("or", "and")}


# --------------------------------------------------------------------------- sites
def _tokens(source: str) -> list[tokenize.TokenInfo]:
    return [t for t in tokenize.generate_tokens(io.StringIO(source).readline)
            if t.type in (tokenize.OP, tokenize.NAME)]


def _first_after(tokens, pos: tuple[int, int], text: str):
    for t in tokens:
        if t.start >= pos and t.string == text:
            return t
    return None


def sites(path: Path) -> list[dict]:
    """Every mutation of ``path`` (relative to the checkout): file, line, col, old, new."""
    source = (ROOT / path).read_text()
    tree = ast.parse(source)
    tokens = _tokens(source)
    out = []

    def add(tok, new):
        if tok is not None:
            out.append({"file": str(path), "line": tok.start[0], "col": tok.start[1],
                        "old": tok.string, "new": new})

    for node in ast.walk(tree):
        if isinstance(node, ast.BinOp) and type(node.op) in BINARY:
            old, new = BINARY[type(node.op)]
            add(_first_after(tokens, (node.left.end_lineno, node.left.end_col_offset), old), new)
        elif isinstance(node, ast.AugAssign) and type(node.op) in AUG:
            old, new = AUG[type(node.op)]
            add(_first_after(tokens, (node.target.end_lineno, node.target.end_col_offset), old),
                new)
        elif isinstance(node, ast.Compare):
            prev = node.left
            for op, right in zip(node.ops, node.comparators):
                if type(op) in COMPARE:
                    old, news = COMPARE[type(op)]
                    tok = _first_after(tokens, (prev.end_lineno, prev.end_col_offset), old)
                    for new in news:
                        add(tok, new)
                prev = right
        elif isinstance(node, ast.BoolOp):
            old, new = BOOL[type(node.op)]
            for value in node.values[:-1]:
                add(_first_after(tokens, (value.end_lineno, value.end_col_offset), old), new)
    # One entry per (position, replacement), in file order.
    uniq = {(s["line"], s["col"], s["new"]): s for s in out}
    return [uniq[k] for k in sorted(uniq)]


def all_sites(group: str = "core") -> list[dict]:
    found = []
    for folder in GROUPS[group]:
        for p in sorted((ROOT / folder).glob("*.py")):
            found.extend(sites(p.relative_to(ROOT)))
    return found


def mutant_id(s: dict) -> str:
    return f"{s['file']}:{s['line']}:{s['col']}:{s['old']}->{s['new']}"


def apply(source: str, s: dict) -> str:
    """``source`` with the operator at (line, col) replaced (checked: it must be there)."""
    lines = source.splitlines(keepends=True)
    line = lines[s["line"] - 1]
    col = s["col"]
    if line[col:col + len(s["old"])] != s["old"]:
        raise ValueError(f"operator {s['old']!r} not at {mutant_id(s)}")
    new = s["new"]
    if s["old"] in ("and", "or"):
        new = new  # words: same token boundaries
    lines[s["line"] - 1] = line[:col] + new + line[col + len(s["old"]):]
    return "".join(lines)


def test_folder(file: str) -> str:
    """The tests of a source file: ``eelenv/<pkg>/…`` → ``tests/<pkg>``, and a top-level
    package's (``baselines/ceiling/x.py``) → ``tests/baselines``."""
    parts = Path(file).parts
    return "tests/" + (parts[1] if parts[0] == "eelenv" else parts[0])


def copy_path(copy: Path, file: str) -> Path:
    """Where a checkout file lies in the scratch copy (:func:`scratch_copy`)."""
    return copy / ("eelenv/" + file if Path(file).parts[0] in NESTED else file)


# --------------------------------------------------------------------------- probe
def probe() -> dict:
    """Deterministic outputs a user sees, as flat lists of floats (run in the copy)."""
    import gymnasium as gym
    import numpy as np

    from eelenv.dynamics.linear import linear_propagator
    from eelenv.dynamics.nonlinear import nonlinear_propagator
    from eelenv.envs import register_envs
    from eelenv.posture import continuation, optimal, passive, proprioceptive, stability
    from eelenv.posture.exposure import exposure_tradeoff
    from eelenv.posture.model import Load

    out: dict = {}

    def put(name, value):
        out[name] = np.asarray(value, dtype=float).ravel().tolist()

    def post(name, p):
        put(name + ".success", [float(bool(p.success))])
        if p.success:
            s = np.linspace(0, 1, 9)
            smp = p.at(s)
            put(name + ".theta", smp.theta)
            put(name + ".xy", [smp.x, smp.y])
            if p.cost is not None:
                put(name + ".cost", [p.cost])

    for drag in (40.0, 300.0):
        post(f"passive{drag}", passive(drag, 1.0))
        post(f"proprio{drag}", proprioceptive(drag, 0.5))
    opt = optimal(300.0)
    post("optimal300", opt)
    # A mutant that makes one of these raise changes behaviour: recorded as an error.
    for name, f in (
            ("stability300", lambda: stability(passive(300.0), count=4).eigenvalues[:4]),
            ("stability_proprio", lambda: stability(proprioceptive(40.0), count=4)
             .eigenvalues[:4]),
            ("continuation", lambda: [p.theta[-1] for p in
                                      continuation("passive", "drag", 200.0, step=50.0).postures
                                      if p.success]),
            ("exposure", lambda: _fields(exposure_tradeoff([0.05, 0.2], samples=9),
                                         ("longest", "highest", "head_height")))):
        try:
            v = np.asarray(f())
            put(name, np.r_[v.real.ravel(), v.imag.ravel()] if np.iscomplexobj(v) else v)
        except Exception as e:
            put(name + ".error", [len(str(e))])
    base = passive(300.0, n=16)
    theta0 = base.at(np.cos(np.pi * np.arange(17) / 16)[::-1] * 0.5 + 0.5).theta
    P = linear_propagator(theta0, Load(drag=300.0), 0.01)
    put("linear.E", P.E)
    put("linear.G", P.G_moment)
    put("linear.g", P.g_flow)
    N = nonlinear_propagator(theta0, Load(drag=300.0), 0.01, 8)
    put("nonlinear.attrs", [getattr(N, "substeps", 0)])
    register_envs()
    rng = np.random.default_rng(0)
    for dyn in ("linear", "nonlinear"):
        env = gym.make("GardenEel-v1", dynamics=dyn)
        obs, _ = env.reset(seed=3)
        rec = [obs]
        for _ in range(60):
            obs, r, term, trunc, info = env.step(rng.uniform(-1, 1, 4).astype(np.float32))
            rec.append(np.r_[obs, r, term, trunc, [info[k] for k in sorted(info)
                                                   if np.isscalar(info[k])]])
            if term or trunc:
                obs, _ = env.reset()
        put(f"env.{dyn}", np.concatenate(rec))
        venv = gym.make_vec("GardenEel-v1", num_envs=3, dynamics=dyn)
        obs, _ = venv.reset(seed=5)
        rec = [obs.ravel()]
        for _ in range(60):
            obs, r, term, trunc, info = venv.step(rng.uniform(-2, 2, (3, 4)).astype(np.float32))
            rec.append(np.r_[obs.ravel(), r, term, trunc])
            rec.extend(np.asarray(info[k], dtype=float).ravel() for k in sorted(info)
                       if not k.startswith("_") and k != "final_obs")
            if "final_obs" in info:
                rec.append(np.asarray([x for x in info["final_obs"] if x is not None],
                                      dtype=float).ravel())
        put(f"venv.{dyn}", np.concatenate(rec))
    # the other versions' and rungs' env code: v0's reward, noisy sensing, the reach target
    for env_id in ("GardenEel-v0", "GardenEelSparse-v1", "GardenEelReach-v0"):
        env = gym.make(env_id)
        k = env.action_space.shape[0]
        obs, _ = env.reset(seed=4)
        rec = [obs]
        for _ in range(30):
            obs, r, term, trunc, info = env.step(rng.uniform(-0.3, 0.3, k).astype(np.float32))
            rec.append(np.r_[obs, r, term, trunc, [info[key] for key in sorted(info)
                                                   if np.isscalar(info[key])]])
            if term or trunc:
                obs, _ = env.reset()
        put(f"env.{env_id}", np.concatenate(rec))
    venv = gym.make_vec("GardenEelSparse-v1", num_envs=3)
    obs, _ = venv.reset(seed=6)
    rec = [obs.ravel()]
    for _ in range(30):
        obs, r, term, trunc, info = venv.step(rng.uniform(-0.3, 0.3, (3, 4)).astype(np.float32))
        rec.append(np.r_[obs.ravel(), r, term, trunc])
    put("venv.GardenEelSparse-v1", np.concatenate(rec))
    return out


def probe_baselines() -> dict:
    """Deterministic outputs of the baselines (run in the copy): each controller's
    scored episodes on the default, Weak, Sparse-v1 and Gusts-v0 scenes (costs,
    survival, scores against the shipped references and ceilings, intervals), its
    actions along a seeded rollout, the Kalman gains and the interval helpers."""
    import gymnasium as gym
    import numpy as np

    from eelenv.baselines import LQR, MPC, Passive, Proprioceptive, evaluate
    from eelenv.baselines.observers import kalman_gains
    from eelenv.baselines.references import expert_controller
    from eelenv.baselines.rollout import bootstrap_ci, ceiling_fraction
    from eelenv.dynamics.task import build_task
    from eelenv.envs import register_envs
    from eelenv.tasks import scene_of

    out: dict = {}
    register_envs()

    def put(name, value):
        out[name] = np.asarray(value, dtype=float).ravel().tolist()

    def guarded(name, f, *args):
        # A mutant that makes one of these raise changes behaviour: recorded as an error.
        try:
            f(*args)
        except Exception as e:
            put(name + ".error", [len(type(e).__name__)])

    def score(name, ctrl, scene, seeds):
        r = evaluate(ctrl, scene, seeds=seeds, kicks=1)
        put(name, [r.cost_rate, r.survival, r.score, *r.score_ci, r.ceiling_fraction,
                   *r.ceiling_fraction_ci, r.cost_actuation, r.cost_angle, r.drag_force,
                   r.time_to_failure, r.recovery_time, r.recovered, *r.episode_costs,
                   np.nan if r.growth_rate is None else r.growth_rate])

    def actions(name, ctrl, env_id, steps=40):
        env = gym.make(env_id)
        obs, _ = env.reset(seed=11)
        rec, state, start = [], None, True
        for _ in range(steps):
            a, state = ctrl.predict(obs, state=state, episode_start=np.array([start]))
            rec.append(a)
            obs, _, term, trunc, _ = env.step(a)
            start = term or trunc
            if start:
                obs, _ = env.reset()
        put(name, np.concatenate(rec))

    def controller(label, task):
        if label == "passive":
            return Passive(task)
        if label == "proprio":
            return Proprioceptive(task, 0.5)
        if label in ("lqr", "mpc"):
            return (LQR if label == "lqr" else MPC)(task, shape_weight=100.0)
        return expert_controller(task, 100.0)

    def scored_run(name, label, task, scene, env_id, seeds):
        score(name, controller(label, task), scene, seeds)
        actions(name + ".actions", controller(label, task), env_id)

    seeds = (1000000, 1000001)
    for rung, env_id in (("default", "GardenEel-v1"), ("weak", "GardenEelWeak-v0"),
                         ("sparse-v1", "GardenEelSparse-v1")):
        scene = scene_of(rung)
        task = build_task(scene)
        for label in ("passive", "proprio", "lqr", "mpc", "expert"):
            guarded(f"{rung}.{label}", scored_run, f"{rung}.{label}", label, task, scene,
                    env_id, seeds)
    gusts = scene_of("gusts")
    guarded("gusts.lqr", score, "gusts.lqr", controller("lqr", build_task(gusts)), gusts,
            seeds[:1])
    rng = np.random.default_rng(4)
    F, H = 0.3 * rng.standard_normal((4, 4)), rng.standard_normal((2, 4))
    guarded("kalman", lambda: put("kalman", np.concatenate(
        [g.ravel() for g in kalman_gains(F, H, 0.1 * np.eye(4), 0.01 * np.eye(2),
                                         np.eye(4), 6)])))
    guarded("ci", lambda: put("ci", [*bootstrap_ci([0.1, 0.5, 0.2, 0.9, 0.4]),
                                     ceiling_fraction(3.0, 9.0, 1.0)]))
    return out


def _fields(obj, names):
    return [getattr(obj, a) for a in names]


def _probe_main(target: str, dest: str, group: str = "core") -> None:
    """Run the group's probe, tracing whether any line of ``target`` runs."""
    hit = {"lines": set()}
    target = os.path.abspath(target)

    def local(frame, event, arg):
        if event == "line":
            hit["lines"].add(frame.f_lineno)
        return local

    def glob(frame, event, arg):
        return local if frame.f_code.co_filename == target else None

    sys.settrace(glob)
    try:
        out = probe_baselines() if group == "baselines" else probe()
        err = None
    except Exception as e:  # the probe itself breaking is a behaviour change
        out, err = {}, f"{type(e).__name__}: {e}"
    finally:
        sys.settrace(None)
    Path(dest).write_text(json.dumps({"values": out, "error": err,
                                      "lines": sorted(hit["lines"])}))


def same_values(a: dict, b: dict, rtol: float = PROBE_RTOL) -> tuple[bool, str]:
    import numpy as np

    if set(a) != set(b):
        return False, f"outputs differ: {sorted(set(a) ^ set(b))[:3]}"
    for k in a:
        x, y = np.asarray(a[k], float), np.asarray(b[k], float)
        if x.shape != y.shape:
            return False, f"{k}: shape {x.shape} vs {y.shape}"
        finite = np.abs(y[np.isfinite(y)])  # a NaN entry (an undefined score) sets no scale
        scale = max(float(finite.max()) if finite.size else 0.0, 1e-300)
        if not np.allclose(x, y, rtol=rtol, atol=rtol * scale, equal_nan=True):
            return False, f"{k}: max diff {float(np.nanmax(np.abs(x - y))):.3g}"
    return True, ""


# --------------------------------------------------------------------------- runs
def scratch_copy(dest: Path) -> None:
    """Copy of the checkout that imports as ``eelenv`` from ``dest`` (PYTHONPATH)."""
    shutil.copytree(ROOT / "eelenv", dest / "eelenv",
                    ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copytree(ROOT / "tests", dest / "tests", ignore=shutil.ignore_patterns("__pycache__"))
    for pkg in ("baselines", "training"):
        shutil.copytree(ROOT / pkg, dest / "eelenv" / pkg,
                        ignore=shutil.ignore_patterns("__pycache__"))
    for f in ("pyproject.toml", "README.md", "CONTRIBUTING.md"):
        shutil.copy(ROOT / f, dest / f)
    shutil.copytree(ROOT / "docs", dest / "docs")
    shutil.copytree(ROOT / "tools", dest / "tools", ignore=shutil.ignore_patterns("__pycache__"))


def _run(cmd, cwd: Path, env: dict, timeout: float) -> tuple[str, int, str]:
    proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        text, _ = proc.communicate(timeout=timeout)
        return "done", proc.returncode, text
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        text, _ = proc.communicate()
        return "timeout", -9, text or ""


def _env(copy: Path, cache: Path) -> dict:
    # EELENV_TEST_CACHE: the suite's conftest would otherwise give pytest a fresh cache
    env = dict(os.environ, PYTHONPATH=str(copy), EELENV_CACHE=str(cache),
               EELENV_TEST_CACHE=str(cache),
               OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1",
               PYTHONDONTWRITEBYTECODE="1")
    return env


def fresh_cache(seed_cache: Path, dest: Path) -> Path:
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    for f in seed_cache.glob("base-*.npz"):
        shutil.copy(f, dest / f.name)
    return dest


def run_mutant(s: dict, copy: Path, work: Path, seed_cache: Path, baseline: dict,
               timeout: float, group: str = "core") -> dict:
    src_path = copy_path(copy, s["file"])
    original = src_path.read_text()
    mutated = apply(original, s)
    src_path.write_text(mutated)
    t0 = time.time()
    try:
        env = _env(copy, fresh_cache(seed_cache, work / "cache"))
        state, rc, text = _run([sys.executable, "-m", "pytest", "-x", "-q", "-p",
                                "no:cacheprovider", test_folder(s["file"])],
                               copy, env, timeout)
        rec = dict(s, id=mutant_id(s), tests=test_folder(s["file"]),
                   seconds=round(time.time() - t0, 1))
        if state == "timeout":
            rec["status"] = "timeout"
        elif rc != 0:
            rec["status"] = "killed"
            fails = [ln for ln in text.splitlines() if ln.startswith(("FAILED", "ERROR"))]
            rec["detail"] = (fails[0] if fails else text.strip().splitlines()[-1:] or [""])[0][:200]
        else:
            env = _env(copy, fresh_cache(seed_cache, work / "cache"))
            state, rc, text = _run([sys.executable, str(copy / "tools" / "mutation.py"),
                                    "--probe-run", str(src_path), str(work / "probe.json"),
                                    "--group", group], copy, env, timeout)
            if state == "timeout" or rc != 0:
                rec["status"] = "survived"
                rec["detail"] = f"probe {state} rc={rc}"
            else:
                got = json.loads((work / "probe.json").read_text())
                ok, why = same_values(got["values"], baseline["values"])
                ok = ok and got["error"] == baseline["error"]
                if not ok:
                    rec["status"] = "survived"
                    rec["detail"] = why or f"probe error {got['error']}"
                elif s["line"] not in got["lines"]:
                    rec["status"] = "unexercised"
                else:
                    rec["status"] = "equivalent-looking"
            rec["seconds"] = round(time.time() - t0, 1)
    finally:
        src_path.write_text(original)
    return rec


def report(journal: dict) -> str:
    recs = list(journal["mutants"].values())
    counts: dict[str, int] = {}
    for r in recs:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    k, sv, to = counts.get("killed", 0), counts.get("survived", 0), counts.get("timeout", 0)
    lines = [f"mutants run: {len(recs)} (seed {journal['seed']}, sampled from "
             f"{journal['population']} sites)"]
    lines += [f"  {name}: {counts.get(name, 0)}" for name in
              ("killed", "survived", "timeout", "equivalent-looking", "unexercised")]
    if k + sv + to:
        lines.append(f"kill fraction (killed / (killed + survived + timeout)): "
                     f"{k}/{k + sv + to} = {k / (k + sv + to):.0%}")
    for r in sorted(recs, key=lambda r: r["id"]):
        if r["status"] != "killed":
            lines.append(f"  {r['status']:>18}  {r['id']}  {r.get('detail', '')}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=40, help="mutants to sample (40)")
    ap.add_argument("--seed", type=int, default=15)
    ap.add_argument("--group", choices=sorted(GROUPS), default="core",
                    help="which packages to mutate (core: posture, dynamics, envs)")
    ap.add_argument("--journal", default="mutation-journal.json")
    ap.add_argument("--timeout", type=float, default=180.0, help="seconds per mutant's tests")
    ap.add_argument("--budget", type=float, default=540.0, help="stop after this many seconds")
    ap.add_argument("--only", help="run only the mutants whose id contains one of these "
                    "comma-separated strings (e.g. to re-check survivors after adding tests)")
    ap.add_argument("--report", action="store_true", help="print the journal's summary")
    ap.add_argument("--probe-run", nargs=2, metavar=("TARGET", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.probe_run:
        _probe_main(*args.probe_run, group=args.group)
        return 0
    if args.count < 1:
        raise ValueError(f"count must be positive, got {args.count!r}")
    jpath = Path(args.journal)
    if args.report:  # a summary of what the journal holds, whatever its seed and group
        if not jpath.is_file():
            raise SystemExit(f"no journal at {jpath}")
        print(report(json.loads(jpath.read_text())))
        return 0
    population = all_sites(args.group)
    if jpath.exists():
        journal = json.loads(jpath.read_text())
        if journal["seed"] != args.seed:
            raise ValueError(f"journal {jpath} has seed {journal['seed']}, not {args.seed}")
        if journal.get("group", "core") != args.group:
            raise ValueError(f"journal {jpath} is of group {journal.get('group', 'core')!r}, "
                             f"not {args.group!r}")
    else:
        journal = {"seed": args.seed, "group": args.group, "population": len(population),
                   "mutants": {}}
    head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, text=True,
                          capture_output=True).stdout.strip()
    sample = random.Random(args.seed).sample(population, min(args.count, len(population)))
    if args.only:
        wanted = args.only.split(",")
        sample = [s for s in population if any(w in mutant_id(s) for w in wanted)]
    todo = [s for s in sample if mutant_id(s) not in journal["mutants"]]
    print(f"{len(todo)} of {len(sample)} sampled mutants to run", flush=True)
    start = time.time()
    with tempfile.TemporaryDirectory(prefix="eelenv-mutation-") as tmp:
        work = Path(tmp)
        copy = work / "src"
        scratch_copy(copy)
        seed_cache = Path(os.environ.get("EELENV_CACHE", Path.home() / ".cache" / "eelenv"))
        # The reference numbers belong to this version of the probe: a changed probe
        # (or tool) gets its own baseline file instead of being compared with old numbers.
        tag = hashlib.sha256(Path(__file__).read_bytes()).hexdigest()[:12]
        base_file = jpath.with_suffix(f".baseline-{args.group}-{tag}.json")
        if base_file.exists():
            baseline = json.loads(base_file.read_text())
        else:
            # Unmutated: the tests must pass and the probe gives the reference numbers.
            for folder in sorted({test_folder(s["file"]) for s in todo}):
                state, rc, text = _run([sys.executable, "-m", "pytest", "-x", "-q", "-p",
                                        "no:cacheprovider", folder], copy,
                                       _env(copy, fresh_cache(seed_cache, work / "cache")),
                                       args.timeout)
                if rc != 0:
                    print(text[-3000:])
                    raise SystemExit(f"unmutated {folder} does not pass: no mutation run")
            state, rc, text = _run([sys.executable, str(copy / "tools" / "mutation.py"),
                                    "--probe-run", "-", str(work / "probe.json"),
                                    "--group", args.group], copy,
                                   _env(copy, fresh_cache(seed_cache, work / "cache")),
                                   args.timeout)
            baseline = json.loads((work / "probe.json").read_text())
            if rc != 0 or baseline["error"]:
                raise SystemExit(f"unmutated probe failed: {baseline['error']}\n{text[-2000:]}")
            base_file.write_text(json.dumps(baseline))
        for s in todo:
            if time.time() - start > args.budget:
                print("budget spent; rerun to continue", flush=True)
                break
            rec = run_mutant(s, copy, work, seed_cache, baseline, args.timeout, args.group)
            rec["commit"] = head  # the tests it ran against (plus uncommitted edits)
            journal["mutants"][rec["id"]] = rec
            tmpj = jpath.with_suffix(".tmp")
            tmpj.write_text(json.dumps(journal, indent=1))
            os.replace(tmpj, jpath)
            print(f"{rec['status']:>18} {rec['seconds']:6.1f}s  {rec['id']}", flush=True)
    print(report(journal))
    return 0


if __name__ == "__main__":
    sys.exit(main())
