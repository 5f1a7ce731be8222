"""Package hygiene: a light import, a typed public API, a working CLI."""

import json
import subprocess
import sys

import eelenv

HEAVY = ("casadi", "torch", "stable_baselines3", "matplotlib")


def test_import_is_light():
    code = ("import sys, json, eelenv; "
            f"print(json.dumps([m for m in {HEAVY!r} if m in sys.modules]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert json.loads(out.stdout) == []


def test_public_api():
    assert eelenv.__version__
    for name in eelenv.__all__:
        assert hasattr(eelenv, name), name
    p = eelenv.passive(10.0)
    assert isinstance(p, eelenv.Posture)


def test_cli_solve_and_errors():
    ok = subprocess.run([sys.executable, "-m", "eelenv", "solve", "passive", "--drag", "10"],
                        capture_output=True, text=True)
    assert ok.returncode == 0 and "passive(drag=10" in ok.stdout and "stable" in ok.stdout
    bad = subprocess.run([sys.executable, "-m", "eelenv", "solve", "passive", "--drag", "-3"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "drag" in bad.stderr


ROOT = __import__("pathlib").Path(__file__).resolve().parent.parent


def _lint_imports(where):
    """Plain ``lint-imports`` (the contracts of ``where``'s pyproject.toml) on the
    ``eelenv`` package found first on the path from ``where``."""
    import os
    from pathlib import Path

    exe = Path(sys.executable).with_name("lint-imports")
    env = {**os.environ, "PYTHONPATH": str(where)}
    return subprocess.run([str(exe), "--no-cache"], cwd=where, env=env, capture_output=True,
                          text=True)


def test_import_layers_contract_is_kept():
    """physics core → envs → baselines → training → command line (pyproject's
    import-linter contracts), read by plain ``lint-imports`` from the checkout: the
    layout is the installed one (eelenv/baselines and eelenv/training are links to the
    top-level folders), so the tool needs no staged copy."""
    for name in ("baselines", "training"):  # links, not copies: the code lives once
        link = ROOT / "eelenv" / name
        assert link.is_symlink() and link.resolve() == ROOT / name, name
    r = _lint_imports(ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "0 broken" in r.stdout


def test_import_layers_contract_catches_an_upward_import(tmp_path):
    """The same check fails when a core module imports the baselines, or the core
    imports gymnasium, or a package imports in a circle (on a copy of the package,
    its linked folders copied as files, a sub-package of them included)."""
    import shutil

    shutil.copytree(ROOT / "eelenv", tmp_path / "eelenv",
                    ignore=shutil.ignore_patterns("__pycache__", "data"))
    shutil.copy(ROOT / "pyproject.toml", tmp_path)
    assert _lint_imports(tmp_path).returncode == 0
    ceiling = tmp_path / "eelenv" / "baselines" / "ceiling" / "linear.py"
    ceiling.write_text(ceiling.read_text() + "\nimport eelenv.training.train\n")
    r = _lint_imports(tmp_path)
    assert r.returncode != 0 and "eelenv.baselines is not allowed to import" in r.stdout
    ceiling.write_text(ceiling.read_text().replace("\nimport eelenv.training.train\n", ""))
    model = tmp_path / "eelenv" / "posture" / "spectral.py"
    model.write_text(model.read_text() + "\nimport eelenv.baselines.scoring\n")
    r = _lint_imports(tmp_path)
    assert r.returncode != 0
    assert "eelenv.posture is not allowed to import eelenv.baselines" in r.stdout
    model.write_text(model.read_text().replace("import eelenv.baselines.scoring\n",
                                               "import gymnasium\n"))
    r = _lint_imports(tmp_path)
    assert r.returncode != 0 and "gymnasium" in r.stdout
    model.write_text(model.read_text().replace("\nimport gymnasium\n", "\n"))
    # a circle inside a package, by a lazy import: rollout is below references
    rollout = tmp_path / "eelenv" / "baselines" / "rollout.py"
    rollout.write_text(rollout.read_text()
                       + "\n\ndef _late():\n    from .references import reference_scores\n")
    r = _lint_imports(tmp_path)
    assert r.returncode != 0
    assert "No cycles are allowed in eelenv.baselines" in r.stdout, r.stdout


def test_no_generic_top_level_packages_are_installed():
    """baselines/ and training/ install as eelenv.baselines and eelenv.training."""
    code = ("import importlib.util as u, os; os.chdir('/'); "
            "print(u.find_spec('baselines') is None, u.find_spec('training') is None, "
            "u.find_spec('eelenv.baselines') is not None, "
            "u.find_spec('eelenv.training') is not None)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, cwd="/")
    assert out.stdout.split() == ["True", "True", "True", "True"]


def test_eel_script_delegates_every_command_to_the_cli():
    """``./eel --help`` is eelenv's help (test and lint listed), and ``./eel lint --help``
    prints help instead of running ruff."""
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    if not list((root / ".venv").glob(".eelenv-installed-*")):
        import pytest

        pytest.skip("./eel has not set up .venv here (it would install)")
    for argv, usage in ((["--help"], "usage: eelenv [-h] [--version] COMMAND"),
                        (["lint", "--help"], "usage: eelenv lint [-h]"),
                        (["test", "--help"], "usage: eelenv test [-h]")):
        r = subprocess.run(["bash", str(root / "eel"), *argv], capture_output=True,
                           text=True, timeout=60)
        assert r.returncode == 0 and r.stdout.startswith(usage), (argv, r.stdout, r.stderr)
    r = subprocess.run(["bash", str(root / "eel"), "--help"], capture_output=True, text=True)
    assert "    test " in r.stdout and "    lint " in r.stdout
