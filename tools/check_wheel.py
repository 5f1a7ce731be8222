"""Build the wheel and the sdist, check them, and use the wheel as a pip user would.

    .venv/bin/python tools/check_wheel.py [--keep DIR]

1. ``python -m build`` writes the sdist and the wheel, and ``twine check`` validates
   their metadata (the README renders as the long description);
2. the wheel must hold the data the package reads at run time: the shipped policies
   and their sidecars, the reference episodes, the ceilings, the default base posture
   and propagator, the training hyperparameters and ``py.typed``;
3. a fresh virtualenv outside the checkout gets ``pip install <wheel>`` (the core
   install, no extra), and a smoke script run from an empty folder makes every
   published id, steps it and a batched copy, and finds a shipped policy by task name,
   with ``eelenv`` imported from the virtualenv, not from this checkout.

Exit status 0 when all hold; otherwise the first failure is printed (status 1). CI runs
it (``.ci/run``).
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import tempfile
import time
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

#: Files (patterns, glob syntax) the wheel must contain, each matching at least one entry.
REQUIRED = (
    "eelenv/py.typed",
    "eelenv/data/default_base.npz",
    "eelenv/data/default_propagator.npz",
    "eelenv/data/ppo_default.zip",
    "eelenv/data/ppo_default.sidecar.npz",
    "eelenv/data/sac_gusts.zip",
    "eelenv/data/bc_default.npz",
    "eelenv/data/references/references_default.json",
    "eelenv/data/references/references_reach.json",
    "eelenv/data/ceiling/ceiling_default.json",
    "eelenv/data/bases/base-*.npz",
    "eelenv/training/hyperparams/ppo.yml",
    "eelenv/training/hyperparams/sac.yml",
    "eelenv/baselines/references.py",
)

SMOKE = r"""
import json, sys
import gymnasium as gym
import numpy as np
import eelenv
from eelenv.tasks import published_ids

assert "site-packages" in eelenv.__file__, eelenv.__file__
ids = published_ids()
for env_id in ids:
    env = gym.make(env_id)
    obs, _ = env.reset(seed=0)
    for _ in range(3):
        obs, r, term, trunc, info = env.step(np.zeros(env.action_space.shape, np.float32))
        assert np.all(np.isfinite(obs)) and np.isfinite(r), env_id
        if term or trunc:
            break
envs = gym.make_vec("GardenEel-v1", num_envs=4)
obs, _ = envs.reset(seed=1)
obs, *_ = envs.step(np.zeros(envs.action_space.shape, np.float32))
assert obs.shape[0] == 4
assert eelenv.shipped_model_path("GardenEelGusts-v0").is_file()
print(json.dumps({"ids": ids, "eelenv": eelenv.__file__}))
"""


def _run(cmd: list[str], **kw: object) -> subprocess.CompletedProcess[str]:
    out = subprocess.run(cmd, capture_output=True, text=True, **kw)  # type: ignore[call-overload]
    if out.returncode != 0:
        tail = "\n".join((out.stdout + out.stderr).strip().splitlines()[-15:])
        raise RuntimeError(f"`{' '.join(map(str, cmd))}` exited {out.returncode}:\n{tail}")
    return out


def check(work: Path) -> dict[str, float]:
    """Steps 1-3 in ``work``; the seconds each took."""
    times = {}
    t0 = time.perf_counter()
    dist = work / "dist"
    shutil.rmtree(dist, ignore_errors=True)  # --keep: a second run builds afresh
    _run([sys.executable, "-m", "build", "--outdir", str(dist), str(ROOT)])
    wheels, sdists = sorted(dist.glob("*.whl")), sorted(dist.glob("*.tar.gz"))
    if len(wheels) != 1 or len(sdists) != 1:
        raise RuntimeError(f"build: expected one wheel and one sdist in {dist}, got "
                           f"{[p.name for p in dist.iterdir()]}")
    _run([sys.executable, "-m", "twine", "check", "--strict", *map(str, wheels + sdists)])
    times["build and twine check"] = time.perf_counter() - t0
    names = zipfile.ZipFile(wheels[0]).namelist()
    from fnmatch import fnmatch

    missing = [p for p in REQUIRED if not any(fnmatch(n, p) for n in names)]
    if missing:
        raise RuntimeError(f"the wheel lacks {missing}")
    t0 = time.perf_counter()
    venv = work / "venv"
    shutil.rmtree(venv, ignore_errors=True)
    _run([sys.executable, "-m", "venv", str(venv)])
    py = venv / "bin" / "python"
    _run([str(py), "-m", "pip", "install", "--quiet", "--disable-pip-version-check",
          str(wheels[0])])
    times["pip install (core)"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    empty = work / "elsewhere"
    empty.mkdir(exist_ok=True)
    out = _run([str(py), "-c", SMOKE], cwd=empty,
               env={"PATH": "/usr/bin:/bin", "HOME": str(work), "OPENBLAS_NUM_THREADS": "1"})
    print(out.stdout.strip().splitlines()[-1])
    times["smoke"] = time.perf_counter() - t0
    return times


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="tools/check_wheel.py", description=__doc__.split("\n\n")[0])
    ap.add_argument("--keep", default=None, metavar="DIR",
                    help="work in DIR and keep it (default: a temporary folder, removed)")
    args = ap.parse_args(argv)
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="eelenv-wheel-"))
    work.mkdir(parents=True, exist_ok=True)
    try:
        times = check(work)
    except RuntimeError as exc:
        print(f"check_wheel: {exc}", file=sys.stderr)
        return 1
    finally:
        if not args.keep:
            shutil.rmtree(work, ignore_errors=True)
    print("check_wheel: ok (" + ", ".join(f"{k} {v:.0f} s" for k, v in times.items()) + ")")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
