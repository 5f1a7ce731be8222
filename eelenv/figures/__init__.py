"""The paper's figures (docs/model.md §6), one module per figure, with their data.

``eelenv figures [--quick] [--out DIR] [NAME ...]`` regenerates them; each writes
``NAME.png`` and ``NAME.json`` (the plotted data) atomically, and the figures drawn
from sweeps keep the sweeps' journals in ``DIR/sweeps`` (a rerun resumes them):
nothing is written outside ``DIR``. matplotlib is imported only here, with the Agg
backend.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from typing import Any

from ..progress import progress, terminal_text
from . import equilibria, optimal

#: name -> (function(quick, journals) -> (figure, data), description); ``journals``: the
#: folder of the sweep journals a figure drawn from sweeps keeps (the others draw none)
FIGURES: dict[str, tuple[Callable[..., tuple[Any, dict]], str]] = {
    **equilibria.FIGURES,
    **optimal.FIGURES,
}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="eelenv figures", description=terminal_text(__doc__))
    ap.add_argument("names", nargs="*", metavar="NAME",
                    help=f"figures to make, from {', '.join(FIGURES)} (default: all)")
    ap.add_argument("--quick", action="store_true", help="fast low-resolution pass (CI)")
    ap.add_argument("--out", default="results/figures",
                    help="output folder (default: %(default)s)")
    args = ap.parse_args(argv)
    names = args.names or list(FIGURES)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure name(s) {unknown}; choose from {list(FIGURES)}")
    from ..plotting import save
    from ..validation import check_out_dir

    out = check_out_dir(args.out, "--out")  # before any work (sweep journals go below)
    bar = progress(names, desc="figures", unit="fig")
    for name in bar:
        t0 = time.perf_counter()
        fig, data = FIGURES[name][0](args.quick, journals=out / "sweeps")
        data["_seconds"] = time.perf_counter() - t0
        data["_quick"] = args.quick
        png = save(fig, data, out / name)
        bar.write(f"{name}: {png} ({data['_seconds']:.1f} s) — {FIGURES[name][1]}")
    return 0
