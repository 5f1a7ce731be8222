"""Continuation: reach large drag, report folds, follow them with arclength."""

from dataclasses import replace

import numpy as np
import pytest

from eelenv.posture import continuation, passive, proprioceptive


def test_passive_reaches_large_drag_from_zero():
    b = continuation("passive", "drag", 1e4)
    assert b.success, b.message
    v = b.values
    assert v[0] == 0.0 and v[-1] == 1e4 and np.all(np.diff(v) > 0)
    direct = passive(1e4)
    assert np.abs(b[-1].at(direct.sigma).theta - direct.theta).max() < 1e-9
    # The shape never jumps: successive head angles move by less than the cap.
    assert np.abs(np.diff(b.table()["head_angle"])).max() < 0.2 + 1e-12
    # A passive filament bends downstream: every loaded point reclines (x(1) > 0).
    assert all(p.head_x > 0 for p in b.postures[1:])


@pytest.mark.parametrize("method", ["natural", "arclength"])
def test_downward_sweep_and_buoyancy_parameter(method):
    # Pseudo-arclength needs ∂F/∂Λ_B = cos θ for its tangent.
    b = continuation("passive", "buoyancy", -5.0, drag=50.0, method=method)
    assert b.success and b.values[-1] == -5.0, b.message
    direct = passive(50.0, -5.0)
    assert abs(b[-1].head_x - direct.head_x) < 1e-9


def test_natural_continuation_stops_at_a_fold_and_says_so():
    b = continuation("proprioceptive", "drag", 300.0)
    assert not b.success
    assert "fold" in b.message and "arclength" in b.message
    assert 100.0 < b.values[-1] < 130.0


def test_arclength_follows_folds_and_points_are_solutions():
    b = continuation("proprioceptive", "drag", 300.0, method="arclength", scale=30.0,
                     max_step=0.5)
    assert b.success, b.message
    assert len(b.folds) >= 2
    v = b.values
    # The parameter really turns back: it is not monotone along the branch.
    assert np.any(np.diff(v) < 0) and np.any(np.diff(v) > 0)
    # Each point is a solution: Newton from it at its own parameter does not move.
    for p in b.postures[:: max(1, len(b) // 8)]:
        q = proprioceptive(p.drag, guess=p, n=p.spectral.n)
        assert q.success and np.abs(q.theta - p.theta).max() < 1e-9
    # At the first fold the turning point is a local maximum of Λ̄ along the path.
    first = b.folds[0]
    i = int(np.argmin(np.abs(v - first)))
    assert v[: i + 1].max() == pytest.approx(first, rel=0.02)
    # Labels flip along the branch and the flips are located.
    assert len(b.label_changes) >= 1


def test_branch_reports_admissibility_changes():
    b = continuation("proprioceptive", "drag", 300.0, method="arclength", scale=30.0,
                     max_step=0.5)
    assert len(b.admissibility_changes) >= 1
    assert not b.admissible.all() and b.admissible[0]


def test_bad_arguments():
    with pytest.raises(ValueError, match="parameter"):
        continuation("passive", "stiffness", 10.0)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="method"):
        continuation("passive", "drag", 10.0, method="secant")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="start"):
        continuation("optimal", "drag", 10.0)
    with pytest.raises(ValueError, match="stop"):
        continuation("passive", "drag", -1.0)
    with pytest.raises(ValueError, match="unknown parameter"):
        continuation("passive", "drag", 10.0, gravity=1.0)


def test_tip_angle_continuation_matches_direct_solves():
    import math

    b = continuation("proprioceptive", "tip_angle", 3 * math.pi / 4, drag=20.0)
    assert b.success and b[-1].head_angle == pytest.approx(3 * math.pi / 4, abs=1e-12)
    d = proprioceptive(20.0, tip_angle=3 * math.pi / 4)
    assert np.abs(d.theta - b[-1].at(d.sigma).theta).max() < 1e-10
    a = continuation("proprioceptive", "tip_angle", math.pi / 2, drag=60.0,
                     method="arclength", scale=1.0)
    assert a.success and abs(a[-1].head_angle - math.pi / 2) < 1e-12
    with pytest.raises(ValueError, match="proprioceptive"):
        continuation("passive", "tip_angle", 1.0)


# ----------------------------------------------------------------------------------
# The stepper on synthetic problems with known answers
# ----------------------------------------------------------------------------------
def _shape(v, flip):
    """A fake posture: θ jumps by 2 rad where v crosses ``flip``; label by side."""
    from types import SimpleNamespace

    side = v >= flip
    return SimpleNamespace(success=True, branch="reclining" if side else "forward",
                           theta=np.full(5, 2.0 if side else 0.0) + 1e-3 * v, value=v)


def test_walk_bisects_a_jump_to_the_requested_width():
    from eelenv.posture.stepper import walk

    flip, calls = 37.3, []

    def solve(v, guess):
        calls.append((v, guess))
        return _shape(v, flip)

    b = walk(solve, [0.0, 20.0, 40.0, 60.0], None, parameter="p",
             jumped=lambda a, c: a.branch != c.branch, refine=0.5, jump_angle=1.0)
    assert b.success and len(b.jumps) == 1
    j = b.jumps[0]
    assert j.a < flip <= j.b and j.b - j.a <= 0.5 and j.step == 20.0
    # The located value is the bracket's midpoint (geometric on a log sweep): within
    # half the bracket of the true flip.
    assert abs(j.location - flip) <= 0.25 and j.record()["location"] == j.location
    assert j.location == pytest.approx(0.5 * (j.a + j.b), rel=1e-15)
    assert replace(j, a=10.0, b=1000.0, log=True).location == pytest.approx(100.0, rel=1e-15)
    assert (j.before.branch, j.after.branch, j.continuous) == ("forward", "reclining", False)
    # Bisection points are in solve order, before the point that revealed the jump,
    # and each is warm-started from the last point on the old branch.
    notes = [n["refine"] for n in b.notes]
    assert notes[:2] == [False, False] and notes[-2:] == [False, False] and any(notes)
    for v, guess in calls:
        if 20.0 < v < 40.0:
            assert guess.branch == "forward" and guess.value < v
    assert b.last.value == 60.0


def test_walk_retries_and_stops_after_consecutive_failures():
    from types import SimpleNamespace

    from eelenv.posture.stepper import walk

    def solve(v, guess):
        ok = v < 3 or guess == "cold"  # warm solves fail from 3 on; cold ones succeed
        return SimpleNamespace(success=ok and v < 5, branch="forward", theta=np.zeros(3))

    b = walk(solve, [1, 2, 3, 4, 5, 6, 7, 8], "cold", parameter="p", retry=lambda last: "cold",
             stop_on_failure=False, max_failures=2)
    assert [n["accepted"] for n in b.notes] == [True, True, True, True, False, False]
    assert [n["retried"] for n in b.notes] == [False, False, True, True, True, True]
    assert not b.success and "2 consecutive failures" in b.message


def test_step_rules_reproduce_their_sequences():
    from eelenv.posture.stepper import Additive, Relative, adaptive

    seen = []

    def easy(value, trial):
        seen.append(trial)
        return True, True

    out = adaptive(easy, 0.0, 10.0, Additive(0.0, 10.0, step=1.0, min_step=1e-3, max_step=3.0))
    # h = 1 → 1.6 → 2.56 → 3 (capped); the last step is cut to land on 10 exactly.
    assert out.status == "reached" and seen == pytest.approx([1.0, 2.6, 5.16, 8.16, 10.0])
    assert seen[-1] == 10.0
    seen.clear()
    out = adaptive(easy, 0.0, 1.0, Relative(1 / 64))
    # r = 2 → 3 → 4 (capped): 1/64, 3/64, 12/64, 48/64, then 1.
    assert out.status == "reached" and seen == [1 / 64, 3 / 64, 12 / 64, 48 / 64, 1.0]
    stalls = adaptive(lambda v, t: (False, False), 0.0, 1.0,
                      Additive(0.0, 1.0, step=0.5, min_step=0.1, max_step=1.0))
    # Rejected steps 0.5, 0.25, 0.125; the next, 0.0625, is below min_step.
    assert stalls.status == "stalled" and stalls.attempts == 3 and stalls.value == 0.0


def test_walk_of_no_values_is_an_empty_success():
    from eelenv.posture.stepper import walk

    b = walk(lambda v, g: 1 / 0, [], None, parameter="p")
    assert b.success and len(b) == 0 and b.last is None
