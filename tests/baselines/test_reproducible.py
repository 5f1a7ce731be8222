"""The published leaderboard reproduces: the shipped learned policies' scores, recomputed
against the shipped references, equal the README's cells to the printed digits on the
linear rungs and within :data:`NONLINEAR_TOLERANCE` on the nonlinear ones (survival
equal), with one BLAS thread and with two (which sum the batched products in another
order)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")

ROOT = Path(__file__).resolve().parents[2]

#: The linear rungs: their episodes are exact linear algebra, so rounding is all that a
#: machine or a thread count can change.
LINEAR = ("GardenEelForward-v0", "GardenEel-v1", "GardenEelWeak-v0", "GardenEelSparse-v0")
#: The nonlinear rungs with a shipped learned policy (Gusts-v1 has none).
NONLINEAR = ("GardenEelGusts-v0", "GardenEelSwitch-v0", "GardenEelReach-v0")
#: How far a nonlinear rung's recomputed score may lie from the published one. On one
#: machine its steps are the same to the bit whatever the batching (the compiled kernels
#: work column by column; docs/numerics.md), so the printed digits come back; another
#: CPU or compiler may round the integrator's arithmetic differently, and 400 nonlinear
#: steps can carry that into the last printed digit, not into a held or lost episode.
NONLINEAR_TOLERANCE = 1e-3

_SCORE = """
import json, sys
from eelenv.baselines.compare import build_controller, shipped_label
from eelenv.baselines.report import score_text
from eelenv.baselines.references import reference_scores
from eelenv.baselines.scoring import DEFAULT_SEEDS, evaluate
from eelenv.tasks import rung_of, scene_of
out = {}
for rung in sys.argv[1:]:
    name = rung_of(rung).scene
    label = shipped_label(name)
    pol = build_controller(scene_of(name), label, {}, name)
    s = evaluate(pol, scene_of(name), seeds=DEFAULT_SEEDS, kicks=0, growth_rate=False)
    out[rung] = f"{score_text(s.as_dict())}, {s.survival:.2g} ({label.split()[0]})"
print(json.dumps(out))
"""


def _published() -> dict[str, str]:
    """The README leaderboard's learned-policy cell of every rung."""
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| task | passive"))
    head = [c.strip() for c in lines[start].strip("|").split("|")]
    col = head.index("learned (shipped)")
    cells = {}
    for line in lines[start + 2:]:
        if not line.startswith("|"):
            break
        row = [c.strip() for c in line.strip("|").split("|")]
        cells[row[0].strip("`")] = row[col]
    return cells


def _recomputed(rungs: tuple[str, ...], threads: str) -> dict[str, str]:
    """The shipped learned policy's leaderboard cell of each rung, recomputed in a fresh
    process with ``threads`` BLAS threads."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": threads, "OMP_NUM_THREADS": threads}
    out = subprocess.run([sys.executable, "-c", _SCORE, *rungs], capture_output=True,
                         text=True, env=env, cwd=ROOT, check=False)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow  # 4 rungs × 32 episodes of each shipped policy, twice
@pytest.mark.parametrize("threads", ["1", "2"])
def test_the_shipped_policies_scores_on_the_linear_rungs_reproduce_to_the_printed_digits(
        threads):
    got, published = _recomputed(LINEAR, threads), _published()
    for rung in LINEAR:
        assert got[rung] == published[rung], (rung, threads)


def _parts(cell: str) -> tuple[float, str]:
    """(score, "survival (algo)") of a leaderboard cell "0.94 [0.9329, 0.9471], 1 (sac)"."""
    score, rest = cell.split(" [", 1)
    return float(score), rest.split("], ", 1)[1]


@pytest.mark.slow  # 3 rungs × 32 episodes of each shipped policy, twice
@pytest.mark.parametrize("threads", ["1", "2"])
def test_the_shipped_policies_scores_on_the_nonlinear_rungs_reproduce_within_the_tolerance(
        threads):
    got, published = _recomputed(NONLINEAR, threads), _published()
    for rung in NONLINEAR:
        (g, g_rest), (p, p_rest) = _parts(got[rung]), _parts(published[rung])
        assert abs(g - p) <= NONLINEAR_TOLERANCE and g_rest == p_rest, (rung, threads,
                                                                      got[rung])
