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


@pytest.mark.slow  # minutes (17 on a loaded machine): the Radau reference twice a step
def test_gusts_v1_stays_within_1e_2_rad_along_large_motions_where_v0_does_not():
    """GardenEelGusts-v1 at its defaults (issue 24): every step of the large-motion
    episodes (the 5-step transient from 0.6 rad to the held range, small random actions
    that swing beyond 0.6 rad, the expert's swing to the loss) within 1e-2 rad of the
    collocation reference, one step and along the trajectory, the losing step counted.
    GardenEelGusts-v0's 3 fixed sub-steps are not, on the transient."""
    from eelenv.bench.stepping import RANDOM_SEEDS, large_motion_accuracy

    rows = large_motion_accuracy(scene_of("gusts-v1"), random_seeds=RANDOM_SEEDS[:2],
                                 expert_seeds=(1_000_001,))
    assert [r["episode"] for r in rows] == ["transient", "random 1000001", "random 1000002",
                                            "expert 1000001"]
    for r in rows:
        assert r["steps"] >= 5 and r["max_dtheta"] > 1.0, r  # lost: a swing past the range
        assert r["error"] <= 1e-2 and r["trajectory_error"] <= 1e-2, r
    v0 = large_motion_accuracy(scene_of("gusts"), episodes=("transient",))[0]
    assert v0["steps"] == 5 and 1.0 < v0["max_dtheta"] < 1.1
    assert v0["trajectory_error"] > 2e-2  # 2.6e-2: the 2.7e-2


def test_large_motion_inputs_are_checked():
    from eelenv.bench.stepping import UniformActions

    for bad in (0.0, -0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="scale"):
            UniformActions(4, bad)
    with pytest.raises(ValueError, match="window"):
        episode_accuracy(scene_of("gusts-v1"), UniformActions(4, 0.03), steps=2, m=16,
                         trajectory=True, window=0)
