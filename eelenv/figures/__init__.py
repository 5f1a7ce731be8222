"""The paper's figures (SPEC §6), one module per figure, with their data.

``eelenv figures [--quick] [--out DIR] [NAME ...]`` regenerates them; each writes
``NAME.png`` and ``NAME.json`` (the plotted data) atomically. matplotlib is
imported only here, with the Agg backend.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from . import equilibria, optimal

#: name -> (function(quick) -> (figure, data), description)
FIGURES: dict[str, tuple[Callable[[bool], tuple[Any, dict]], str]] = {
    **equilibria.FIGURES,
    **optimal.FIGURES,
}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="eelenv figures", description=__doc__)
    ap.add_argument("names", nargs="*", help=f"figures to make (default all): {list(FIGURES)}")
    ap.add_argument("--quick", action="store_true", help="fast low-resolution pass (CI)")
    ap.add_argument("--out", default="results/figures", help="output folder")
    args = ap.parse_args(argv)
    names = args.names or list(FIGURES)
    unknown = [n for n in names if n not in FIGURES]
    if unknown:
        raise ValueError(f"unknown figure name(s) {unknown}; choose from {list(FIGURES)}")
    from tqdm.auto import tqdm

    from ..plotting import save

    out = Path(args.out)
    for name in tqdm(names, desc="figures", unit="fig"):
        t0 = time.perf_counter()
        fig, data = FIGURES[name][0](args.quick)
        data["_seconds"] = time.perf_counter() - t0
        data["_quick"] = args.quick
        png = save(fig, data, out / name)
        tqdm.write(f"{name}: {png} ({data['_seconds']:.1f} s) — {FIGURES[name][1]}")
    return 0
