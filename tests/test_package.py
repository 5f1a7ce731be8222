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
