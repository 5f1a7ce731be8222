"""Command line: ``eelenv solve | compare | sweep | figures | bench`` (``python -m eelenv``).

Heavy libraries are imported inside the commands that use them.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence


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
        print(f"  spectrum: leading eigenvalues {sp.eigenvalues[:4]} "
              f"({'stable' if sp.stable else 'UNSTABLE'}; {sp.message})")
    return 0 if p.success else 1


def _cmd_compare(args: argparse.Namespace) -> int:
    from eelenv.baselines.compare import main as compare_main

    return compare_main(args.rest)


BENCHES = ("equilibrium", "stepping", "control", "env", "expert")


def _cmd_bench(args: argparse.Namespace) -> int:
    """Run benchmarks; write JSON and work-precision PNGs under ``--out``."""
    import importlib
    from pathlib import Path

    from .bench import plots

    names = args.names or list(BENCHES)
    unknown = [n for n in names if n not in BENCHES]
    if unknown:
        raise ValueError(f"unknown benchmark(s) {unknown}; choose from {list(BENCHES)}")
    out = Path(args.out)
    for name in names:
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
                print("(matplotlib missing: no plot)")
        elif name == "env":
            import json

            from .io import atomic_write_bytes

            atomic_write_bytes(out / "bench_env.json", json.dumps(rep, indent=1).encode())
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from .experiments import main as experiments_main

    return experiments_main(args.rest)


def _cmd_figures(args: argparse.Namespace) -> int:
    from .figures import main as figures_main

    return figures_main(args.rest)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="eelenv", description=__doc__)
    sub = ap.add_subparsers(dest="command", required=True)

    s = sub.add_parser("solve", help="solve one equilibrium posture")
    s.add_argument("kind", choices=["passive", "proprioceptive", "optimal"])
    s.add_argument("--guess", choices=["forward", "reclining"], default="reclining",
                   help="branch to start the optimal solve from")
    s.add_argument("--drag", type=float, default=300.0)
    s.add_argument("--buoyancy", type=float, default=0.0)
    s.add_argument("--no-stability", dest="stability", action="store_false")
    s.set_defaults(func=_cmd_solve)

    c = sub.add_parser("compare", help="controller comparison on the scenes (main job)",
                       add_help=False)
    c.add_argument("rest", nargs=argparse.REMAINDER)
    c.set_defaults(func=_cmd_compare)

    w = sub.add_parser("sweep", help="regenerate the paper's sweep data (resumable; Dask)",
                       add_help=False)
    w.add_argument("rest", nargs=argparse.REMAINDER)
    w.set_defaults(func=_cmd_sweep)

    f = sub.add_parser("figures", help="regenerate the paper's figures (PNG + data)",
                       add_help=False)
    f.add_argument("rest", nargs=argparse.REMAINDER)
    f.set_defaults(func=_cmd_figures)

    b = sub.add_parser("bench", help="run time against error benchmarks (JSON + PNG)")
    b.add_argument("names", nargs="*", help="equilibrium, stepping, control, env (default all)")
    b.add_argument("--quick", action="store_true", help="fewer repetitions")
    b.add_argument("--out", default="results/bench", help="output folder")
    b.set_defaults(func=_cmd_bench)
    return ap


#: Commands with their own argument parsers: everything after the name is theirs.
_DELEGATED = {"sweep": _cmd_sweep, "figures": _cmd_figures, "compare": _cmd_compare}


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in _DELEGATED:
        try:
            return int(_DELEGATED[argv[0]](argparse.Namespace(rest=argv[1:])))
        except ValueError as e:
            print(f"eelenv: error: {e}", file=sys.stderr)
            return 2
        except RuntimeError as e:  # a solver failure, reported with its reason
            print(f"eelenv: failed: {e}", file=sys.stderr)
            return 1
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except ValueError as e:
        print(f"eelenv: error: {e}", file=sys.stderr)
        return 2
