"""The command line as a user meets it: help text, exit codes, missing extras."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import numpy as np
import pytest

from eelenv import cli

#: reST that must not reach a terminal: ``literal``, :role:`x`, `x`.
RST = re.compile(r"``|:[a-z]+:`|`")


def run_main(capsys, *argv):
    """``eelenv ARGV`` in this process: (exit status, stdout, stderr)."""
    try:
        rc = cli.main(list(argv))
    except SystemExit as e:  # argparse's --help, --version and usage errors
        rc = e.code
    out = capsys.readouterr()
    return rc, out.out, out.err


def run_cli(*argv, pre="", timeout=120):
    """``python -m eelenv ARGV`` in a fresh interpreter, after running ``pre``."""
    code = f"import sys\n{pre}\nfrom eelenv.cli import main\nraise SystemExit(main({list(argv)!r}))"
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=timeout)


def test_version(capsys):
    import eelenv

    rc, out, _ = run_main(capsys, "--version")
    assert rc == 0 and out.strip() == f"eelenv {eelenv.__version__}"


@pytest.mark.parametrize(("argv", "message"), [
    (["comapre"], "unknown command 'comapre'; did you mean 'compare'?"),
    (["ladder_runs"], "unknown command 'ladder_runs'; did you mean 'ladder-runs'?"),
    (["--verison"], "unknown option '--verison'; did you mean '--version'?"),
    (["xyzzy"], "unknown command 'xyzzy'; choose from solve, compare"),
])
def test_a_misspelt_command_or_option_names_the_nearest(capsys, argv, message):
    rc, out, err = run_main(capsys, *argv)
    assert rc == 2 and out == "" and message in err


@pytest.mark.parametrize("name", list(cli.TRAINING_COMMANDS))
def test_every_training_tool_is_an_eelenv_command(capsys, name):
    """``eelenv NAME --help`` is the module's own parser (python -m eelenv.training.MODULE)."""
    module = cli.TRAINING_COMMANDS[name][0]
    with pytest.raises(SystemExit) as exc:
        cli.main([name, "--help"])
    assert exc.value.code == 0
    assert f"python -m eelenv.training.{module}" in capsys.readouterr().out


def test_top_level_help_lists_every_command_without_rest_markup(capsys):
    rc, out, _ = run_main(capsys, "--help")
    assert rc == 0
    listed = re.findall(r"^    ([\w-]+)", out, flags=re.MULTILINE)
    assert listed == ["solve", "compare", "sweep", "figures", "tables",
                      *cli.TRAINING_COMMANDS, "bench", "animate", "test", "lint"]
    assert not RST.search(out), out


@pytest.mark.parametrize("command", ["solve", "bench", "animate", "test", "lint",
                                     "figures"])
def test_command_help_is_plain_text_and_documents_every_option(capsys, command, monkeypatch):
    monkeypatch.setattr(subprocess, "call", lambda *a, **k: pytest.fail("help ran a command"))
    rc, out, err = run_main(capsys, command, "--help")
    assert rc == 0 and out.startswith(f"usage: eelenv {command}"), err
    assert not RST.search(out), out
    _, subs = cli.build_parser()
    if command in subs:
        for action in subs[command]._actions:
            assert action.help, f"{command}: {action.dest} has no help"


def test_solve_help_gives_units_and_defaults(capsys):
    _, out, _ = run_main(capsys, "solve", "--help")
    flat = " ".join(out.split())
    assert re.search(r"--drag Λ_D .*dimensionless.*default: 300\)", flat)
    assert re.search(r"--buoyancy Λ_B .*dimensionless.*default: 0\)", flat)
    assert "default: reclining" in flat


def test_a_misspelt_option_is_the_commands_usage_error():
    r = run_cli("bench", "--quik")
    assert r.returncode == 2 and r.stdout == ""
    assert r.stderr.startswith("usage: eelenv bench")
    assert "eelenv bench: error: unrecognized arguments: --quik" in r.stderr


def test_an_unknown_benchmark_is_a_usage_error(capsys):
    rc, _, err = run_main(capsys, "bench", "stepping", "nope")
    assert rc == 2 and "unknown benchmark 'nope'" in err and "equilibrium" in err


def test_test_passes_its_arguments_to_pytest_unchanged(capsys, monkeypatch):
    calls = []
    monkeypatch.setattr(subprocess, "call", lambda argv, **kw: calls.append((argv, kw)) or 5)
    rc, _, _ = run_main(capsys, "test", "-q", "-x", "-m", "slow", "tests/test_cli.py")
    assert rc == 5  # pytest's exit status is ours
    (argv, kw), = calls
    assert argv == [sys.executable, "-m", "pytest", "-q", "-x", "-m", "slow",
                    "tests/test_cli.py"]
    assert kw["cwd"] == cli.source_root()


def test_lint_stops_at_the_first_failure(capsys, monkeypatch):
    calls = []
    monkeypatch.setattr(subprocess, "call", lambda argv, **kw: calls.append(argv) or 1)
    assert run_main(capsys, "lint")[0] == 1
    assert calls == [[sys.executable, "-m", "ruff", "check", "."]]


def test_eigenvalues_print_as_real_numbers_when_real(capsys):
    assert cli.format_eigenvalues([complex(-55.725, -0.0), -3.0]) == "[-55.725, -3]"
    assert cli.format_eigenvalues([complex(1.5, 2.0), complex(1.5, -2.0)]) == \
        "[1.5+2i, 1.5-2i]"
    rc, out, _ = run_main(capsys, "solve", "passive", "--drag", "300")
    assert rc == 0
    spectrum = re.search(r"leading eigenvalues \[(.*?)\]", out).group(1)
    assert "j" not in spectrum and "i" not in spectrum
    assert float(spectrum.split(",")[0]) == pytest.approx(-86.364261, abs=1e-4)  # README


@pytest.mark.parametrize(("argv", "blocked", "hint"), [
    (["solve", "optimal", "--drag", "10"], "casadi",
     "eelenv solve needs the optional dependency casadi: pip install 'eelenv[control]'"),
    (["figures", "--quick", "fig2a"], "matplotlib",
     "eelenv figures needs the optional dependency matplotlib: "
     "pip install 'eelenv[figures]'"),
    (["compare", "--quick", "--episodes", "2"], "gymnasium",
     "eelenv compare needs the optional dependency gymnasium: pip install 'eelenv[env]'"),
    # checked before any work: the comparison's expert needs CasADi ([rl] brings it)
    (["compare", "--quick", "--episodes", "2"], "casadi",
     "eelenv compare needs the optional dependency casadi: pip install 'eelenv[control]'"),
    (["train", "--scene", "default"], "stable_baselines3",
     "eelenv train needs the optional dependency stable-baselines3: pip install 'eelenv[rl]'"),
    (["datasets", "--tasks", "ladder"], "minari",
     "eelenv datasets needs the optional dependency minari: pip install 'eelenv[offline]'"),
    (["aggregate", "runs"], "rliable",
     "eelenv aggregate needs the optional dependency rliable: pip install 'eelenv[rl]'"),
])
def test_a_missing_extra_is_one_line_naming_it(argv, blocked, hint, tmp_path):
    """As after ``pip install .`` without extras: the import fails (a None entry in
    sys.modules makes ``import X`` raise ModuleNotFoundError), the CLI names the extra."""
    out = [] if argv[0] == "solve" else ["--out", str(tmp_path)]
    r = run_cli(*argv, *out, pre=f"sys.modules[{blocked!r}] = None")
    assert r.returncode == 2, r.stderr
    assert r.stderr.splitlines() == [hint]


def test_a_missing_core_module_is_not_dressed_up_as_an_extra(capsys, monkeypatch):
    def boom(args):
        raise ModuleNotFoundError("No module named 'scipy'", name="scipy")

    monkeypatch.setattr(cli, "_cmd_solve", boom)
    with pytest.raises(ModuleNotFoundError, match="scipy"):
        cli.main(["solve", "passive"])


def test_every_extra_named_exists_and_provides_the_module():
    """EXTRAS agrees with the installed package's metadata (pyproject's extras)."""
    from importlib.metadata import metadata, requires

    extras = set(metadata("eelenv").get_all("Provides-Extra"))
    reqs = requires("eelenv")
    for module, (what, extra) in cli.EXTRAS.items():
        assert extra in extras, (module, extra)
        if module == "torch":  # pinned and installed first; stable-baselines3 requires it
            what = "stable-baselines3"
        name = re.split(r"[\[<>=; ]", what)[0]
        assert any(r.startswith(name) and f'extra == "{extra}"' in r for r in reqs), \
            (module, what, extra)


def test_terminal_text_strips_rest_markup():
    from eelenv.progress import terminal_text

    doc = """Summary with ``code`` and :func:`eelenv.posture.stability`.

        See :class:`~eelenv.scene.Scene`, :mod:`eelenv.dynamics.noise` and `x`;
        every field is a keyword argument::

            gym.make("GardenEel-v1")
        """
    assert terminal_text(doc) == (
        "Summary with code and eelenv.posture.stability.\n\n"
        "See Scene, eelenv.dynamics.noise and x;\n"
        "every field is a keyword argument:\n\n"
        '    gym.make("GardenEel-v1")')


class _Stream:
    def __init__(self, tty):
        self.tty = tty

    def isatty(self):
        return self.tty


def test_progress_bars_only_on_a_terminal_unless_forced(monkeypatch):
    from eelenv.progress import show_progress

    monkeypatch.delenv("EELENV_PROGRESS", raising=False)
    assert show_progress(_Stream(True)) and not show_progress(_Stream(False))
    assert not show_progress(object())  # no isatty at all: a log, not a terminal
    monkeypatch.setenv("EELENV_PROGRESS", "1")
    assert show_progress(_Stream(False))
    monkeypatch.setenv("EELENV_PROGRESS", "0")
    assert not show_progress(_Stream(True))
    monkeypatch.setenv("EELENV_PROGRESS", "yes")
    with pytest.raises(ValueError, match="EELENV_PROGRESS.*'yes'"):
        show_progress()


def test_progress_prints_nothing_off_a_terminal_and_nothing_for_short_work(capsys,
                                                                           monkeypatch):
    import time

    from eelenv.progress import progress

    monkeypatch.delenv("EELENV_PROGRESS", raising=False)  # pytest's stderr is no tty
    bar = progress(range(50), desc="off", delay=0.0)
    assert bar.disable and sum(bar) == 1225
    monkeypatch.setenv("EELENV_PROGRESS", "1")
    assert sum(progress(range(50), desc="short")) == 1225  # well under DELAY
    assert progress(range(3), enabled=False).disable  # the caller's --no-progress wins
    assert capsys.readouterr().err == ""
    for _ in progress(range(3), desc="long", delay=0.05):  # work that outlasts the delay
        time.sleep(0.05)
    err = capsys.readouterr().err
    assert "long" in err and "3/3" in err


@pytest.mark.slow
def test_compare_prints_no_solver_banner_and_no_progress_frames(tmp_path):
    """The main job's stdout is the table only (no qpOASES licence banner from building
    the QP) and its stderr carries no carriage-return bar frames when it is a log.
    About 6 s alone on this machine, longer under load: slow."""
    r = subprocess.run([sys.executable, "-m", "eelenv", "compare", "--quick", "--episodes",
                        "2", "--out", str(tmp_path)], capture_output=True, text=True,
                       timeout=300, env={**os.environ,
                                         "OPENBLAS_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stderr
    assert "qpOASES" not in r.stdout
    assert "scene 'default'" in r.stdout and "mpc" in r.stdout
    assert "\r" not in r.stderr


def test_frame_steps():
    from eelenv.figures.animation import frame_steps

    assert frame_steps(12, slow=3, stride=4) == [0, 1, 2, 3, 7, 11, 12]
    assert frame_steps(5, slow=40) == [0, 1, 2, 3, 4, 5]
    assert frame_steps(400) == [*range(41), *range(45, 401, 5)]
    with pytest.raises(ValueError, match="stride must be at least 1, got 0"):
        frame_steps(10, stride=0)
    for bad in (12.0, 2.5, True, "3", float("nan")):
        with pytest.raises(ValueError, match="steps"):
            frame_steps(bad)


def test_animate_writes_a_small_gif_of_the_three_panels(tmp_path):
    """The GIF has one frame per drawn step, three env frames (480 × 280) side by side
    under a 70-pixel header, scaled, and the picture moves."""
    from PIL import Image

    gif = tmp_path / "eel.gif"
    r = run_cli("animate", "--out", str(gif), "--steps", "6", "--slow", "3",
                "--stride", "2", "--scale", "0.5")
    assert r.returncode == 0, r.stderr
    assert f"wrote {gif}: 6 frames, 720×175" in r.stdout
    assert "passive" in r.stdout and "expert" in r.stdout and "ppo (shipped)" in r.stdout
    assert gif.stat().st_size < 2e6
    with Image.open(gif) as im:
        assert im.n_frames == 6 and im.size == (720, 175)
        frames = []
        for k in range(im.n_frames):
            im.seek(k)
            frames.append(np.asarray(im.convert("L"), dtype=float))
    assert np.abs(frames[-1] - frames[0]).max() > 50  # it moves


def test_the_committed_animation_is_small():
    from pathlib import Path

    from PIL import Image

    gif = Path(__file__).resolve().parent.parent / "docs" / "figures" / "garden_eel.gif"
    assert gif.stat().st_size < 2e6
    from eelenv.figures.animation import frame_steps

    with Image.open(gif) as im:
        assert im.n_frames == len(frame_steps(400))  # made with the defaults
