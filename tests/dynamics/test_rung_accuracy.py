"""The nonlinear rungs are accurate along the motion they produce (issue 13): every step
of a controlled Gusts episode against the independent collocation/Radau reference."""

from __future__ import annotations

import pytest

pytest.importorskip("gymnasium")

from eelenv.baselines.controllers import LQR  # noqa: E402

from eelenv.bench.stepping import episode_accuracy  # noqa: E402
from eelenv.dynamics.task import build_task  # noqa: E402
from eelenv.tasks import scene_of  # noqa: E402


def _error(**overrides):
    scene = scene_of("gusts", **overrides)
    return episode_accuracy(scene, LQR(build_task(scene), shape_weight=3000.0), steps=30, m=32)


@pytest.mark.slow  # ~1-3 min: the Radau reference at every step
def test_gusts_steps_stay_within_1e_2_rad_of_the_reference_during_large_motions():
    got = _error()
    assert got["steps"] == 30 and got["max_dtheta"] > 0.3  # far beyond the linear range
    assert got["error"] <= 1e-2
    # the preset's automatic sub-steps (3) are what keep it there: one sub-step is off
    # by several times more (second order: (3/1)² = 9 at small steps)
    fixed = _error(substeps=1)
    assert fixed["error"] > 3 * got["error"]
