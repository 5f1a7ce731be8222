"""The paper's sweep data (docs/model.md §6): optimal postures along Λ_D, α, Λ_B, ℳ and the
feasibility diagram, as resumable parallel sweeps.

One module per job:

* :mod:`.records` — the record of one point (scalars, fields, spectrum);
* :mod:`.lines` — one line: a warm-started continuation of
  :func:`eelenv.posture.control.optimal` with jump bisection (:func:`optimal_line`);
* :mod:`.feasible` — the feasibility strategy across bound sets (:func:`feasibility_line`);
* :mod:`.post` — post-processing of records (columns, crossovers, segments, nesting);
* :mod:`.paper` — the paper's settings, grids and experiments (:data:`EXPERIMENTS`);
* :mod:`.cli` — ``eelenv sweep`` (:func:`main`, :func:`run`).

Lines name their task as ``"eelenv.experiments:optimal_line"`` (and
``…:feasibility_line``), so journals written before this package was split resume.
"""

from .cli import build_parser, main, run, summary
from .feasible import feasibility_line
from .lines import optimal_line
from .paper import (
    BOUND_SETS,
    EXPERIMENTS,
    PAPER,
    alpha,
    alpha_lines,
    branches,
    branches_lines,
    buoyancy,
    buoyancy_lines,
    feasibility,
    feasibility_lines,
    moment_bound,
    moment_bound_lines,
)
from .post import crossovers, nesting_violations, point_columns, segments
from .records import point_record

__all__ = [
    "BOUND_SETS",
    "EXPERIMENTS",
    "PAPER",
    "alpha",
    "alpha_lines",
    "branches",
    "branches_lines",
    "build_parser",
    "buoyancy",
    "buoyancy_lines",
    "crossovers",
    "feasibility",
    "feasibility_line",
    "feasibility_lines",
    "main",
    "moment_bound",
    "moment_bound_lines",
    "nesting_violations",
    "optimal_line",
    "point_columns",
    "point_record",
    "run",
    "segments",
    "summary",
]
