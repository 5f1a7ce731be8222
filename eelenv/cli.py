"""The eelenv command line (``eelenv COMMAND`` or ``python -m eelenv COMMAND``).

Solve a posture, compare the controllers, rerun the paper's sweeps and figures,
time the solvers, animate the env; in a source checkout also run the tests and the
linters. ``eelenv COMMAND --help`` describes each command.

Heavy libraries are imported inside the commands that use them; a command whose
optional dependency is missing says which extra to install (exit status 2).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .io import source_root
from .progress import terminal_text

#: Top-level module of an optional dependency -> (what to name, the extra providing it).
#: tests/test_cli.py checks every extra named here against the package's metadata.
EXTRAS: dict[str, tuple[str, str]] = {
    "casadi": ("casadi", "control"),
    "clarabel": ("clarabel", "control"),
    "gymnasium": ("gymnasium", "env"),
    "matplotlib": ("matplotlib", "figures"),
    "stable_baselines3": ("stable-baselines3", "rl"),
    "torch": ("torch", "rl"),
    "yaml": ("pyyaml", "rl"),
    "tensorboard": ("tensorboard", "rl"),
    "sb3_contrib": ("sb3-contrib", "rl"),
    "optuna": ("optuna", "rl"),
    "rliable": ("rliable", "rl"),
    "minari": ("minari", "offline"),
    "moviepy": ("moviepy", "video"),
    "dask": ("dask", "sweeps"),
    "distributed": ("dask[distributed]", "sweeps"),
    "pytest": ("pytest", "dev"),
    "ruff": ("ruff", "dev"),
    "importlinter": ("import-linter", "dev"),
    "hypothesis": ("hypothesis", "dev"),
}

BENCHES = ("equilibrium", "stepping", "control", "env", "training", "expert")


def format_eigenvalues(values: Any) -> str:
    """Eigenvalues as ``[-55.725, 3.1+2i]``: real numbers when the imaginary part is 0.

    np.linalg.eig returns the real eigenvalues of a real matrix with an imaginary
    part of exactly ±0, so no tolerance is needed to tell them apart.
    """
    out = []
    for z in values:
        z = complex(z)
        out.append(f"{z.real:.6g}" if z.imag == 0 else f"{z.real:.6g}{z.imag:+.6g}i")
    return "[" + ", ".join(out) + "]"


def _cmd_solve(args: argparse.Namespace) -> int:
    from .posture import passive, proprioceptive, stability

    if args.kind == "optimal":
        from .posture import optimal

        p = optimal(args.drag, args.buoyancy, guess=args.guess)
    else:
        solver = passive if args.kind == "passive" else proprioceptive
        p = solver(args.drag, args.buoyancy)
    print(p.summary())
    if p.success and args.stability:
        sp = stability(p)
        print(f"  spectrum: leading eigenvalues {format_eigenvalues(sp.eigenvalues[:4])} "
              f"({'stable' if sp.stable else 'UNSTABLE'}; {sp.message})")
    return 0 if p.success else 1


def _cmd_compare(argv: list[str]) -> int:
    from eelenv.baselines.compare import main as compare_main

    return int(compare_main(argv))


def _cmd_tables(argv: list[str]) -> int:
    from .tables import main as tables_main

    return int(tables_main(argv))


def _cmd_sweep(argv: list[str]) -> int:
    from .experiments import main as experiments_main

    return int(experiments_main(argv))


def _cmd_figures(argv: list[str]) -> int:
    from .figures import main as figures_main

    return int(figures_main(argv))


def _bench_name(name: str) -> str:
    if name not in BENCHES:
        raise argparse.ArgumentTypeError(f"unknown benchmark {name!r}; choose from "
                                         f"{', '.join(BENCHES)}")
    return name


def _cmd_bench(args: argparse.Namespace) -> int:
    import importlib

    from .bench import plots
    from .validation import check_out_dir

    out = Path(args.out)
    try:  # before any benchmark runs, not after the first one's work
        check_out_dir(out, "--out")
    except ValueError as exc:
        print(f"eelenv bench: error: {exc}", file=sys.stderr)
        return 2
    for name in args.names or list(BENCHES):
        print(f"\n######## bench {name}")
        mod = importlib.import_module(f".bench.{name}", __package__)
        kw = {"out": str(out / f"bench_{name}.json")} if name in ("equilibrium",
                                                                  "stepping") else {}
        rep = mod.main(quick=args.quick, **kw)
        draw = getattr(plots, name, None)
        if draw is not None:
            try:
                print(f"wrote {draw(rep, out / f'bench_{name}')}")
            except ImportError:
                print("(matplotlib missing: no plot; pip install 'eelenv[figures]')")
        elif name in ("env", "training"):
            import json

            from .io import atomic_write_bytes

            atomic_write_bytes(out / f"bench_{name}.json", json.dumps(rep, indent=1).encode())
    return 0


def _cmd_animate(args: argparse.Namespace) -> int:
    from .figures.animation import PANELS, animate

    rep = animate(args.out, scene=args.scene, panels=args.panels or PANELS, seed=args.seed,
                  steps=args.steps, slow=args.slow, stride=args.stride, fps=args.fps,
                  scale=args.scale)
    w, h = rep["size"]
    print(f"wrote {rep['path']}: {rep['frames']} frames, {w}×{h}, {rep['bytes'] / 1e6:.2f} MB "
          f"(seed {rep['seed']}, {rep['steps']} steps)")
    for label, p in rep["panels"].items():
        held = ("held to the end" if p["lost_at_step"] is None
                else f"posture lost at step {p['lost_at_step']}")
        print(f"  {label:16s} {held}; return {p['return']:.5g}")
    return 0


def _require(module: str) -> None:
    """Raise ModuleNotFoundError (reported with its extra) when ``module`` is missing."""
    import importlib.util

    if sys.modules.get(module, ...) is None or importlib.util.find_spec(module) is None:
        raise ModuleNotFoundError(f"No module named {module!r}", name=module)


def _cmd_test(args: argparse.Namespace) -> int:
    import subprocess

    root = source_root()
    _require("pytest")
    return subprocess.call([sys.executable, "-m", "pytest", *args.pytest_args], cwd=root)


def _cmd_lint(args: argparse.Namespace) -> int:
    import subprocess

    root = source_root()
    _require("ruff")
    _require("importlinter")
    rc = subprocess.call([sys.executable, "-m", "ruff", "check", "."], cwd=root)
    if rc != 0:
        return rc
    return subprocess.call([str(Path(sys.executable).with_name("lint-imports"))], cwd=root)


#: The training tools, each ``eelenv NAME`` as well as ``python -m eelenv.training.MODULE``:
#: command name -> (module, help).
TRAINING_COMMANDS: dict[str, tuple[str, str]] = {
    "train": ("train", "train an SB3 / sb3-contrib policy on a task (resumable)"),
    "ladder-runs": ("ladder_runs", "a resumable plan of (algorithm, rung, seed) runs"),
    "tune": ("tune", "Optuna hyperparameter search (a study in a database)"),
    "aggregate": ("aggregate", "rliable aggregates of run folders (IQM, optimality gap)"),
    "ship": ("ship", "ship the best run per rung into eelenv/data"),
    "archive": ("archive", "archive run records (configs, curves, scores)"),
    "datasets": ("datasets", "record Minari datasets of controller rollouts"),
    "bc": ("bc", "behaviour cloning of the expert datasets"),
    "defaults-check": ("defaults_check", "SB3 with its library defaults on the holds"),
    "summarize": ("summarize", "summarise a folder of training runs"),
}


def _training_command(module: str) -> Callable[[list[str]], int]:
    def run(argv: list[str]) -> int:
        import importlib

        return int(importlib.import_module(f"eelenv.training.{module}").main(argv))

    return run


#: What each command needs beyond the core install, checked before it starts (a missing
#: one is the one-line hint naming its extra, exit status 2, not a failure half-way):
#: the comparison and everything that scores against the expert needs CasADi (its QPs)
#: and Clarabel (the ceiling, the hedging expert's fallback); training needs SB3 and torch.
_SCORING = ("casadi", "clarabel")
_TRAINING = ("torch", "stable_baselines3", "sb3_contrib", "yaml", *_SCORING)
REQUIRES: dict[str, tuple[str, ...]] = {
    "compare": _SCORING,
    "train": _TRAINING,
    "ladder-runs": (*_TRAINING, "rliable"),
    "tune": (*_TRAINING, "optuna"),
    "aggregate": ("rliable",),
    "ship": _TRAINING,
    "datasets": ("minari", *_SCORING),
    "bc": ("torch", "minari", *_SCORING),
    "defaults-check": _TRAINING,
}


#: Commands with their own argument parsers: everything after the name is theirs.
_DELEGATED: dict[str, Callable[[list[str]], int]] = {
    "compare": _cmd_compare, "sweep": _cmd_sweep, "figures": _cmd_figures,
    "tables": _cmd_tables,
    **{name: _training_command(mod) for name, (mod, _) in TRAINING_COMMANDS.items()},
}


def _animation_doc() -> str:
    """The animation module's docstring, read without importing it (it is not light)."""
    import ast

    path = Path(__file__).resolve().parent / "figures" / "animation.py"
    return ast.get_docstring(ast.parse(path.read_text(encoding="utf-8"))) or ""


def _version() -> str:
    from . import __version__

    return f"eelenv {__version__}"


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, argparse.ArgumentParser]]:
    """The top-level parser and the parser of each command (by name)."""
    ap = argparse.ArgumentParser(prog="eelenv", description=terminal_text(__doc__),
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--version", action="version", version=_version())
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")
    subs: dict[str, argparse.ArgumentParser] = {}

    def add(name: str, help: str, description: str | None = None,
            **kw: Any) -> argparse.ArgumentParser:
        subs[name] = sub.add_parser(name, help=help, description=description or help,
                                    formatter_class=argparse.RawDescriptionHelpFormatter,
                                    **kw)
        return subs[name]

    _add_solve(add)
    add("compare", "controller comparison on the named scenes (the main job)", add_help=False)
    add("sweep", "rerun the paper's sweeps (resumable; local processes or Dask)",
        add_help=False)
    add("figures", "regenerate the paper's figures (PNG + JSON data)", add_help=False)
    add("tables", "rewrite the published tables from their JSON (--run: rerun their "
        "commands first)", add_help=False)
    for name, (_, text) in TRAINING_COMMANDS.items():
        add(name, text, add_help=False)

    _add_bench(add)
    _add_animate(add)
    _add_test_and_lint(add)
    return ap, subs


def _add_solve(add: Callable[..., argparse.ArgumentParser]) -> None:
    """The ``solve`` command."""
    s = add("solve", "solve one equilibrium or optimal posture and its linear stability",
            "Solve one posture of the filament θ''' + M'' = Λ_B cos θ − Λ_D sin²θ\n"
            "(docs/model.md §2) and print its summary and leading eigenvalues\n"
            "(docs/model.md §3).\n\n"
            "  passive         M = 0, free tip\n"
            "  proprioceptive  head held at θ(1) = π; --drag and --buoyancy are the\n"
            "                  rescaled Λ̄_D, Λ̄_B = Λ B_p/(B_p + B_a)\n"
            "  optimal         least-cost active posture (CasADi + Ipopt, paper\n"
            "                  settings; needs eelenv[control])")
    s.add_argument("kind", choices=["passive", "proprioceptive", "optimal"],
                   help="which posture (see above)")
    s.add_argument("--drag", type=float, default=300.0, metavar="Λ_D",
                   help="drag number Λ_D = l³ρ C_D R v²/B_p, drag relative to bending "
                        "stiffness (dimensionless, ≥ 0; default: %(default)g)")
    s.add_argument("--buoyancy", type=float, default=0.0, metavar="Λ_B",
                   help="buoyancy number Λ_B = l³Δρ g πR²/B_p (dimensionless; negative "
                        "= heavier than water; default: %(default)g)")
    s.add_argument("--guess", choices=["forward", "reclining"], default="reclining",
                   help="optimal only: the branch the solve starts from "
                        "(default: %(default)s)")
    s.add_argument("--no-stability", dest="stability", action="store_false",
                   help="skip the linear stability (eigenvalues with M held fixed)")
    s.set_defaults(func=_cmd_solve)


def _add_bench(add: Callable[..., argparse.ArgumentParser]) -> None:
    """The ``bench`` command."""
    b = add("bench", "time against error of the solvers and the env (JSON + PNG)",
            "Run time-against-error benchmarks and write bench_NAME.json and\n"
            "work-precision plots bench_NAME.png under --out. Speeds measured on a\n"
            "loaded machine are noisy: compare ratios from one run.")
    b.add_argument("names", nargs="*", type=_bench_name, metavar="NAME",
                   help=f"benchmarks to run, from {', '.join(BENCHES)} (default: all)")
    b.add_argument("--quick", action="store_true", help="fewer repetitions (CI)")
    b.add_argument("--out", default="results/bench",
                   help="output folder (default: %(default)s)")
    b.set_defaults(func=_cmd_bench)


def _add_animate(add: Callable[..., argparse.ArgumentParser]) -> None:
    """The ``animate`` command."""
    an = add("animate", "a GIF of one episode under passive, the expert and the shipped "
             "policy", terminal_text(_animation_doc()))
    an.add_argument("--out", default="results/animation/garden_eel.gif",
                    help="the GIF to write (default: %(default)s)")
    an.add_argument("--scene", default="default",
                    help="named scene, as for compare (default: %(default)s)")
    an.add_argument("--panels", nargs="+", metavar="LABEL",
                    help="controllers left to right, by their labels in compare (passive, "
                         "proprioceptive, lqr, mpc, expert-static) or 'learned (shipped)' "
                         "(default: passive, the expert compare normalises on, and the "
                         "shipped policy)")
    an.add_argument("--seed", type=int, help="episode seed, the same for every panel "
                                             "(default: compare's first held-out seed)")
    an.add_argument("--steps", type=int, help="steps played (default: the scene's horizon)")
    an.add_argument("--slow", type=int, default=40,
                    help="the first SLOW steps are all drawn (default: %(default)s)")
    an.add_argument("--stride", type=int, default=5,
                    help="then every STRIDE-th step (default: %(default)s)")
    an.add_argument("--fps", type=float, default=20.0,
                    help="frames per second (default: %(default)g)")
    an.add_argument("--scale", type=float, default=0.75,
                    help="GIF size relative to the env's frames side by side "
                         "(default: %(default)g)")
    an.set_defaults(func=_cmd_animate)


def _add_test_and_lint(add: Callable[..., argparse.ArgumentParser]) -> None:
    """The ``test`` and ``lint`` commands (a source checkout)."""
    t = add("test", "run the test suite (source checkout; pytest)",
            "Run the test suite with pytest in the source checkout. Every argument\n"
            "after 'test' goes to pytest unchanged, e.g. './eel test -q -x\n"
            "tests/test_cli.py'; '-m slow' runs the long tests. pytest's own options:\n"
            "'.venv/bin/python -m pytest --help'.",
            add_help=False)
    t.add_argument("-h", "--help", action="help", help="show this help message and exit")
    t.add_argument("pytest_args", nargs=argparse.REMAINDER, metavar="PYTEST_ARGS",
                   help="passed to pytest unchanged")
    t.set_defaults(func=_cmd_test)

    li = add("lint", "ruff and the import-layer contract (source checkout)",
             "Run 'ruff check .' and 'lint-imports' (the import-linter layer\n"
             "contracts in pyproject.toml) in the source checkout; exit status is the\n"
             "first failure's.")
    li.set_defaults(func=_cmd_lint)


def _missing_extra(command: str, e: ModuleNotFoundError) -> str | None:
    """The one-line hint for a missing optional dependency, or None if it is not one."""
    top = (e.name or "").split(".")[0]
    if top not in EXTRAS:
        return None
    what, extra = EXTRAS[top]
    return (f"eelenv {command} needs the optional dependency {what}: "
            f"pip install 'eelenv[{extra}]'")


#: The top-level options (everything else before a command is a mistake).
_TOP_OPTIONS = ("-h", "--help", "--version")


def _misspelt(argv: list[str]) -> str | None:
    """The error for an unknown command or top-level option, naming it and the nearest
    known one (``eelenv comapre``: did you mean compare?); None if ``argv`` starts
    well."""
    import difflib

    if not argv:
        return None
    first = argv[0]
    if first.startswith("-"):
        if first in _TOP_OPTIONS:
            return None
        kind, known = "option", _TOP_OPTIONS
    else:
        _, subs = build_parser()
        if first in subs:
            return None
        kind, known = "command", tuple(subs)
    near = difflib.get_close_matches(first, known, n=1, cutoff=0.6)
    hint = f"; did you mean {near[0]!r}?" if near else f"; choose from {', '.join(known)}"
    return f"eelenv: unknown {kind} {first!r}{hint}"


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; returns the exit status (2: bad usage or a missing extra)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    wrong = _misspelt(argv)
    if wrong:
        print(wrong + " (eelenv --help lists the commands)", file=sys.stderr)
        return 2
    if argv[:1] == ["test"] and argv[1:2] not in (["-h"], ["--help"]):
        # pytest's options are not ours: passed on unparsed
        command, ns = "test", argparse.Namespace(pytest_args=argv[1:])

        def run() -> int:
            return _cmd_test(ns)
    elif argv and argv[0] in _DELEGATED:
        command, rest = argv[0], argv[1:]

        def run() -> int:
            if not {"-h", "--help"} & set(rest):  # help needs nothing
                for module in REQUIRES.get(command, ()):
                    _require(module)
            return _DELEGATED[command](rest)
    else:
        ap, subs = build_parser()
        args, extra = ap.parse_known_args(argv)
        if extra:  # the command's own usage line, not the top-level one
            subs[args.command].error(f"unrecognized arguments: {' '.join(extra)}")
        command = args.command

        def run() -> int:
            return int(args.func(args))
    try:
        return run()
    except ModuleNotFoundError as e:
        hint = _missing_extra(command, e)
        if hint is None:
            raise
        print(hint, file=sys.stderr)
        return 2
    except ValueError as e:
        print(f"eelenv {command}: error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # a solver failure, reported with its reason
        if command in TRAINING_COMMANDS:
            raise  # from deep in torch or SB3: the traceback is the report
        print(f"eelenv {command}: failed: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"eelenv {command}: interrupted", file=sys.stderr)
        return 130
