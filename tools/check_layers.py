"""Check the import-layer contracts of ``pyproject.toml`` on the installed layout.

import-linter reads a package's files from its folder, but two subpackages live in
top-level folders (``baselines/`` → ``eelenv.baselines``, ``training/`` →
``eelenv.training``, setuptools' package-dir). So the check runs on a staged copy
of the Python files laid out as they install, then calls ``lint-imports`` on it.

    python tools/check_layers.py          # exit 0 when every contract is kept
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def _source_dir(pkg: str, mapping: dict[str, str]) -> str:
    """The folder of ``pkg`` as setuptools finds it: the longest ``package-dir`` prefix
    (``eelenv.baselines.ceiling`` -> ``baselines/ceiling``), else its dotted path."""
    parts = pkg.split(".")
    for i in range(len(parts), 0, -1):
        head = ".".join(parts[:i])
        if head in mapping:
            return "/".join([mapping[head], *parts[i:]])
    return pkg.replace(".", "/")


def stage(dest: Path, root: Path = ROOT) -> Path:
    """Copy the ``.py`` files of every package into ``dest`` as they install."""
    cfg = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]
    mapping = cfg.get("package-dir", {})
    for pkg in cfg["packages"]:
        src = root / _source_dir(pkg, mapping)
        out = dest / pkg.replace(".", "/")
        out.mkdir(parents=True, exist_ok=True)
        for f in src.glob("*.py"):
            shutil.copy2(f, out / f.name)
    return dest


def check(root: Path = ROOT, staged: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``lint-imports`` on the staged layout of ``root`` (or on ``staged``)."""
    with tempfile.TemporaryDirectory() as tmp:
        where = staged if staged is not None else stage(Path(tmp), root)
        exe = Path(sys.executable).with_name("lint-imports")
        env = {**os.environ, "PYTHONPATH": str(where)}
        return subprocess.run([str(exe), str(root / "pyproject.toml"), "--no-cache"],
                              cwd=where, env=env, capture_output=True, text=True)


def main() -> int:
    r = check()
    out = (r.stdout + r.stderr).strip().splitlines()
    # import-linter opens with an ASCII-art banner: print from its first report line.
    start = next((i for i, line in enumerate(out) if line[:1].isalnum()), 0)
    print("\n".join(out[start:]))
    return r.returncode


if __name__ == "__main__":
    raise SystemExit(main())
