"""The comparison in parallel: chunks of episodes join into the run of one process."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from eelenv.baselines.compare import compare, leaderboard, main  # noqa: E402
from eelenv.baselines.controllers import LQR  # noqa: E402
from eelenv.baselines.expert import Expert  # noqa: E402
from eelenv.baselines.scoring import DEFAULT_SEEDS, episode_metrics, merge_metrics, summarise  # noqa: E402

from eelenv.dynamics.task import build_task  # noqa: E402
from eelenv.tasks import scene_of  # noqa: E402

SEEDS = DEFAULT_SEEDS[:6]


@pytest.mark.parametrize("make", [lambda t: LQR(t, shape_weight=3000.0), Expert],
                         ids=["lqr", "expert"])
def test_chunks_of_episodes_merge_into_the_one_batch_run(make):
    scene = scene_of("weak", horizon=120)  # bounds bind: the expert solves QPs
    task = build_task(scene)
    whole = episode_metrics(make(task), scene, SEEDS, kick_seeds=SEEDS[:2])
    parts = [episode_metrics(make(task), scene, SEEDS[:2], kick_seeds=SEEDS[:2]),
             episode_metrics(make(task), scene, SEEDS[2:])]
    merged = merge_metrics(parts)
    for key in ("return", "steps", "failed", "cost_actuation", "cost_angle", "recovery"):
        assert np.allclose(merged[key], whole[key], rtol=1e-12, atol=1e-12, equal_nan=True), key
    rep, rep1 = merged["report"], whole["report"]
    for key in rep1.get("counters", ()):
        if key not in ("seconds", "steps"):  # steps: one per batch step, per chunk
            assert rep[key] == rep1[key], key
    a, b = summarise("x", scene, merged), summarise("x", scene, whole)
    assert a.cost_rate == pytest.approx(b.cost_rate, rel=1e-12)
    assert a.survival == b.survival and a.episode_costs == pytest.approx(b.episode_costs)


def test_merge_sums_counts_and_keeps_statuses():
    part = {"return": np.ones(2), "seconds": 1.0,
            "report": {"counters": ["n", "ok", "status"], "n": 3, "ok": True, "status": "done",
                       "reason": ""}}
    later = {**part, "report": {**part["report"], "reason": "QP failed"}}
    m = merge_metrics([part, later])
    assert m["report"]["n"] == 6 and m["report"]["ok"] is True and m["report"]["status"] == "done"
    assert m["report"]["reason"] == "QP failed"  # a reason only a later chunk met
    assert m["seconds"] == 2.0 and m["return"].tolist() == [1.0] * 4


def test_merge_needs_parts():
    with pytest.raises(ValueError, match="parts"):
        merge_metrics([])


def test_two_workers_give_the_scores_of_one_process(monkeypatch):
    """Every controller split into two chunks of seeds run by two processes."""
    import importlib

    compare_module = importlib.import_module("eelenv.baselines.compare")

    kw = dict(seeds=DEFAULT_SEEDS[:6], quick=True, out=None, progress=False,
              include_shipped=False, horizon=80)
    one = compare(["weak"], workers=1, **kw)
    monkeypatch.setattr(compare_module, "CHUNK_SECONDS", 1e-9)  # split every run
    two = compare(["weak"], workers=2, **kw)
    assert two["workers"] == 2 and one["workers"] == 1
    s1, s2 = one["scenes"]["weak"]["scores"], two["scenes"]["weak"]["scores"]
    assert list(s1) == list(s2)
    for label in s1:
        assert s1[label]["status"] == s2[label]["status"], label
        if s1[label]["status"] != "ok":
            continue
        for key in ("score", "cost_rate", "survival", "cost_actuation"):
            x, y = s1[label][key], s2[label][key]
            assert (math.isnan(x) and math.isnan(y)) or x == pytest.approx(y, rel=1e-9), \
                (label, key)
    assert one["scenes"]["weak"]["traces"].keys() == two["scenes"]["weak"]["traces"].keys()
    # the leaderboard: one row per task, named by its ladder id, each cell a row's score
    board = leaderboard(one).splitlines()
    assert board[0].startswith("| task | passive | proprioceptive | lqr | mpc | expert")
    row = board[2].split(" | ")
    assert row[0] == "| `GardenEelWeak-v0`" and row[1] == f"0, {s1['passive']['survival']:.2g}"
    assert row[3].startswith(f"{s1['lqr']['score']:.4g} [")


def test_bad_workers_and_tasks_are_errors_naming_them(capsys):
    with pytest.raises(ValueError, match="workers must be a positive integer"):
        compare(["default"], workers=0, out=None)
    with pytest.raises(SystemExit):
        main(["--tasks", "GardenEelNope-v0"])
    assert "--tasks: no ladder rung 'GardenEelNope-v0'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--tasks", "ladder", "--scenes", "default"])
    assert "not both" in capsys.readouterr().err


def test_the_leaderboard_puts_every_shipped_policy_in_one_learned_column():
    """A scene's "<algo> (shipped)" row, whatever the algorithm, is the one "learned
    (shipped)" column, its algorithm named; a scene without one shows a dash."""
    def row(score, surv):
        return {"score": score, "score_ci": (score - 0.1, score + 0.05), "survival": surv,
                "status": "ok"}

    base = {"passive": row(0.0, 0.0), "expert": row(1.0, 1.0)}
    report = {"scenes": {
        "weak": {"scores": {**base, "sac (shipped)": row(0.93, 0.5)}},
        "default": {"scores": {**base, "ppo (shipped)": row(0.99, 1.0)}},
        "gusts": {"scores": dict(base)}}}
    lines = leaderboard(report).splitlines()
    assert lines[0] == "| task | passive | expert | learned (shipped) |"
    assert lines[2].endswith("| 0.93 [0.83, 0.98], 0.5 (sac) |")
    assert lines[3].endswith("| 0.99 [0.89, 1.04], 1 (ppo) |")
    assert lines[4].startswith("| `GardenEelGusts-v0` |") and lines[4].endswith("| — |")
    # Below 0.9 of the expert: said under the table (Weak's 0.93 is not; 0.89 is).
    assert len(lines) == 5
    report["scenes"]["weak"]["scores"]["sac (shipped)"] = row(0.89, 0.5)
    report["scenes"]["gusts"]["scores"]["td3 (shipped)"] = row(-0.2, 0.0)
    assert leaderboard(report).splitlines()[5:] == [
        "", "No shipped learned policy reaches 0.9 of the expert on `GardenEelWeak-v0` (0.89), "
            "`GardenEelGusts-v0` (-0.2)."]


def test_a_shipped_behaviour_clone_is_a_row_scored_as_evaluate_scores_it(tmp_path, monkeypatch):
    """``eelenv/data/bc_<scene>.npz`` joins the comparison as "bc (expert clone)" and the
    leaderboard as its own column; its score is evaluate()'s of the same file."""
    import importlib

    from eelenv.baselines.scoring import evaluate

    from eelenv.policies import BCPolicy

    cm = importlib.import_module("eelenv.baselines.compare")
    rng = np.random.default_rng(0)
    scene = scene_of("weak")  # the named task itself: shipped files are for it only
    from eelenv.envs.vector import GardenEelVectorEnv

    env = GardenEelVectorEnv(num_envs=1, scene=scene)
    d, k = env.observation_space.shape[-1], env.action_space.shape[-1]
    env.close()
    pol = BCPolicy(np.zeros(d), np.ones(d), [0.01 * rng.standard_normal((d, k))], [np.zeros(k)])
    path = pol.save(tmp_path / "bc_weak.npz")
    monkeypatch.setattr(cm, "_clone_path", lambda name: tmp_path / f"bc_{name}.npz")
    rep = compare(["weak"], seeds=SEEDS[:2], out=None, progress=False, workers=1,
                  include_shipped=True)
    row = rep["scenes"]["weak"]["scores"][cm.CLONE]
    direct = evaluate(str(path), scene, seeds=SEEDS[:2], kicks=0)
    assert row["cost_rate"] == pytest.approx(direct.cost_rate, rel=1e-12)
    assert row["score"] == pytest.approx(direct.score, rel=1e-9)
    assert leaderboard(rep).splitlines()[0].endswith("| bc (expert clone) |")
