"""The comparison in parallel: chunks of episodes join into the run of one process."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

pytest.importorskip("gymnasium")

from eelenv.baselines.compare import compare, leaderboard, main  # noqa: E402
from eelenv.baselines.controllers import LQR  # noqa: E402
from eelenv.baselines.expert import Expert  # noqa: E402
from eelenv.baselines.report import score_number, score_text  # noqa: E402
from eelenv.baselines.scoring import DEFAULT_SEEDS, episode_metrics, merge_metrics, summarise  # noqa: E402
from eelenv.dynamics.task import build_task  # noqa: E402
from eelenv.tasks import scene_of  # noqa: E402

SEEDS = DEFAULT_SEEDS[:6]


@pytest.mark.parametrize("make", [lambda t: LQR(t, shape_weight=3000.0),
                                  lambda t: Expert(t, shape_weight=3000.0)],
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
    t0 = time.perf_counter()
    one = compare(["weak"], workers=1, **kw)
    wall = time.perf_counter() - t0
    # the report's times are of this run: the evaluation within the whole, the whole
    # within what the caller saw
    assert 0 < one["evaluation_seconds"] <= one["seconds"] <= wall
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
    assert row[3].startswith(f"{score_number(s1['lqr']['score'])} [")


def test_scores_print_to_four_decimals_so_another_cpus_rounding_does_not_show():
    """A passive row recomputed on another CPU scores about ±1e-11 against the shipped
    references (its BLAS rounds differently): printed, it is 0, never "1.4e-11" or
    "-0"; real differences keep their four decimals."""
    assert [score_number(x) for x in (1.4e-11, -9.8e-11, 0.0, 1.0, 0.99995)] == \
        ["0", "0", "0", "1", "1"]
    assert [score_number(x) for x in (0.007591, 1.395, -0.0729, 0.99984)] == \
        ["0.0076", "1.395", "-0.0729", "0.9998"]
    row = {"score": -1.454e-11, "score_ci": (-2.751e-11, 7.1e-12)}
    assert score_text(row) == "0 [0, 0]"
    assert score_text({"score": float("nan")}) == "—"
    # the comparison's text table prints the ceiling fraction (its own 0-1 scale) so too
    from eelenv.baselines.report import table

    nan = float("nan")
    rep = {"scenes": {"forward": {
        "stability": {"stable": True, "branch": "forward", "abscissa": -1.0},
        "scene": {"base": "optimal", "drag": 300.0}, "tuned": {"lqr_shape_weight": 100.0},
        "scores": {"passive": {"score": 1.4e-11, "score_ci": (8.9e-12, 2.2e-11),
                               "ceiling_fraction": 1.39e-11, "cost_rate": 6.04,
                               **dict.fromkeys(("cost_actuation", "cost_angle",
                                                "head_angle_error", "drag_force", "survival",
                                                "time_to_failure", "recovery_time",
                                                "growth_rate"), nan)}}}}}
    cells = table(rep, legend=False).splitlines()[-1].split()
    assert cells[:6] == ["passive", "0", "[0,", "0]", "0", "6.04"], cells


def test_the_ceiling_check_names_the_row_and_episode_above_a_ceiling():
    """The per-episode check of a report: a row 0.5 below the ceiling's cost rate on one
    episode is H/C·0.5 = 20 above it in return, named with its episode; rows above the
    ceiling's cost everywhere give a negative largest excess."""
    from eelenv.baselines.ceiling import ceiling_check, ceiling_costs

    seeds = list(DEFAULT_SEEDS)
    ceil, _ = ceiling_costs(scene_of("weak"), seeds, show=False)
    worse = list(ceil + 1.0)
    better = list(ceil + 1.0)
    better[5] = ceil[5] - 0.5
    rep = {"seeds": seeds, "scenes": {"weak": {"scores": {
        "lqr": {"status": "ok", "episode_costs": worse},
        "mpc": {"status": "ok", "episode_costs": better}}}}}
    row = ceiling_check(rep).splitlines()[2]
    assert row == f"| `GardenEelWeak-v0` | optimal | 20 | mpc | {seeds[5]} |"
    del rep["scenes"]["weak"]["scores"]["mpc"]
    assert ceiling_check(rep).splitlines()[2].split(" | ")[2] == "-40"


def test_bad_workers_and_tasks_are_errors_naming_them(capsys):
    for bad in (0, 1.5, True):
        with pytest.raises(ValueError, match="workers must be") as e:
            compare(["default"], workers=bad, out=None)
        assert e.value.field == "workers"
    with pytest.raises(SystemExit):
        main(["--tasks", "GardenEelNope-v0"])
    assert "--tasks: no ladder rung 'GardenEelNope-v0'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--tasks", "ladder", "--scenes", "default"])
    assert "not both" in capsys.readouterr().err


def test_the_leaderboard_puts_every_shipped_policy_in_one_learned_column():
    """The row a scene's ``learned`` entry names (its shipped policy, whatever the
    algorithm) is the one "learned (shipped)" column, its algorithm named; a scene
    without one shows a dash. The entry decides, not the row's label."""
    def row(score, surv):
        return {"score": score, "score_ci": (score - 0.1, score + 0.05), "survival": surv,
                "status": "ok"}

    def learned(algo):
        return {"label": f"{algo} (shipped)", "algo": algo}

    base = {"passive": row(0.0, 0.0), "expert": row(1.0, 1.0)}
    report = {"scenes": {
        "weak": {"scores": {**base, "sac (shipped)": row(0.93, 0.5)}, "learned": learned("sac")},
        "default": {"scores": {**base, "ppo (shipped)": row(0.99, 1.0)},
                    "learned": learned("ppo")},
        "gusts": {"scores": dict(base), "learned": None}}}
    lines = leaderboard(report).splitlines()
    assert lines[0] == "| task | passive | expert | learned (shipped) |"
    assert lines[2].endswith("| 0.93 [0.83, 0.98], 0.5 (sac) |")
    assert lines[3].endswith("| 0.99 [0.89, 1.04], 1 (ppo) |")
    assert lines[4].startswith("| `GardenEelGusts-v0` |") and lines[4].endswith("| — |")
    # Below 0.9 of the expert: said under the table (Weak's 0.93 is not; 0.89 is).
    assert len(lines) == 5
    report["scenes"]["gusts"]["scores"]["td3 (shipped)"] = row(-0.2, 0.0)  # not named
    assert leaderboard(report).splitlines() == lines
    report["scenes"]["weak"]["scores"]["sac (shipped)"] = row(0.89, 0.5)
    report["scenes"]["gusts"]["learned"] = learned("td3")
    assert leaderboard(report).splitlines()[5:] == [
        "", "No shipped learned policy reaches 0.9 of the expert on `GardenEelWeak-v0` (0.89), "
            "`GardenEelGusts-v0` (-0.2)."]
    # Above the expert beyond its interval: the rung's causal reference, said so (an
    # interval that reaches 1 is not enough)
    report["scenes"]["gusts"]["scores"]["td3 (shipped)"] = row(1.3, 0.28)
    report["scenes"]["default"]["scores"]["ppo (shipped)"] = row(1.05, 1.0)
    tail = leaderboard(report).splitlines()[-1]
    assert tail.startswith("The shipped learned policy beats the expert on "
                           "`GardenEelGusts-v0` (td3, 1.3 [1.2, 1.35]): ")
    assert "causal reference" in tail and "Default" not in tail
    del report["scenes"]["gusts"]["learned"]  # a report written before the entry
    with pytest.raises(ValueError, match="'learned' entry"):
        leaderboard(report)


def test_a_shipped_behaviour_clone_is_a_row_scored_as_evaluate_scores_it(tmp_path, monkeypatch):
    """``eelenv/data/bc_<scene>.npz`` joins the comparison as "bc (expert clone)" and the
    leaderboard as its own column; its score is evaluate()'s of the same file."""
    import importlib
    import importlib.util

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
    import eelenv.policies

    monkeypatch.setattr(eelenv.policies, "shipped_clone_path",
                        lambda name: tmp_path / f"bc_{name}.npz")
    rep = compare(["weak"], seeds=SEEDS[:2], out=None, progress=False, workers=1,
                  include_shipped=True)
    row = rep["scenes"]["weak"]["scores"][cm.CLONE]
    direct = evaluate(str(path), scene, seeds=SEEDS[:2], kicks=0)
    assert row["cost_rate"] == pytest.approx(direct.cost_rate, rel=1e-12)
    assert row["score"] == pytest.approx(direct.score, rel=1e-9)
    assert leaderboard(rep).splitlines()[0].endswith("| bc (expert clone) |")
    # the shipped learned policy's row is named by the report, not found by its label
    learned = rep["scenes"]["weak"]["learned"]
    if importlib.util.find_spec("stable_baselines3") is None:
        assert learned is None
    else:
        from eelenv.policies import shipped_algo, shipped_policy_path

        algo = shipped_algo(shipped_policy_path("weak"))
        assert learned == {"label": f"{algo} (shipped)", "algo": algo}
        assert learned["label"] in rep["scenes"]["weak"]["scores"]


def _no_work(monkeypatch):
    """Make the first piece of a comparison's work fail loudly (in this process:
    ``workers=1``), so a test sees whether a check came before it."""
    import importlib

    cm = importlib.import_module("eelenv.baselines.compare")

    def work(*a, **k):
        raise AssertionError("the comparison started its work")

    monkeypatch.setattr(cm, "base_stability", work)
    return cm


@pytest.mark.parametrize("where", ["/proc/nope", "/proc/self/nope/deeper", "a file"])
def test_an_out_folder_that_cannot_be_written_is_refused_before_the_work(tmp_path, capsys,
                                                                        monkeypatch, where):
    """Before: everything was computed, then a traceback from the write."""
    from eelenv.cli import main as cli_main

    _no_work(monkeypatch)
    if where == "a file":
        where = tmp_path / "notes.md"
        where.write_text("mine")
    argv = ["--scenes", "weak", "--episodes", "2", "--quick", "--workers", "1",
            "--no-progress", "--out", str(where)]
    assert cli_main(["compare", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("eelenv compare: error: --out: "), err
    with pytest.raises(ValueError, match="^out: "):
        compare(["weak"], seeds=SEEDS[:2], out=where, progress=False, workers=1)
    if isinstance(where, type(tmp_path)):
        assert where.read_text() == "mine"


@pytest.mark.parametrize("argv, flag", [
    (["--first-seed", str(2**64 - 1)], "--first-seed + --episodes - 1"),
    (["--first-seed", str(2**64)], "--first-seed"),
    (["--first-seed", "-1"], "--first-seed"),
    (["--first-seed", str(2**64 - 31), "--episodes", "32"], "--first-seed + --episodes - 1"),
    (["--episodes", "1"], "--episodes"), (["--episodes", "-5"], "--episodes")])
def test_seeds_beyond_the_env_s_range_are_refused_up_front(tmp_path, capsys, monkeypatch, argv,
                                                          flag):
    """Before: --first-seed 2**64 − 1 ran every controller, marked every row failed (the
    env refused the seeds) and exited 0. The env's own rule: seeds in [0, 2**64)."""
    from eelenv.cli import main as cli_main

    _no_work(monkeypatch)
    out = tmp_path / "out"
    assert cli_main(["compare", "--scenes", "weak", "--workers", "1", "--no-progress",
                     "--out", str(out), *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"eelenv compare: error: {flag} "), err
    assert not out.exists()


def test_compare_refuses_bad_seeds_and_episodes_naming_them(monkeypatch):
    _no_work(monkeypatch)
    for kw, name in ((dict(seeds=[100, 2**64]), r"seeds\[1\]"), (dict(seeds=[100, -1]),
                     r"seeds\[1\]"), (dict(seeds=[1.0, 2]), r"seeds\[0\]"),
                     (dict(seeds=[None, 2]), r"seeds\[0\]"), (dict(seeds=[]), "seeds"),
                     (dict(episodes=1.5), "episodes"), (dict(episodes=1), "episodes")):
        with pytest.raises(ValueError, match=f"^{name} "):
            compare(["weak"], out=None, progress=False, workers=1, **kw)


TINY_RUN = ["--scenes", "weak", "--set", "horizon=4", "--episodes", "2", "--quick",
            "--workers", "1", "--no-progress"]


def test_a_run_with_a_failed_row_exits_1_naming_it_in_the_last_line(tmp_path, capsys):
    """Before: a row that failed (here a --policy file that is not a policy) still gave
    exit status 0. The table and the files are written all the same; the seeds at the
    top of the env's range run."""
    junk = tmp_path / "junk.zip"
    junk.write_bytes(b"not a zip")
    out = tmp_path / "out"
    # the last two seeds the env takes: accepted, and every other row scores
    assert main([*TINY_RUN, "--out", str(out), "--policy", f"junk={junk}",
                 "--first-seed", str(2**64 - 2)]) == 1
    got = capsys.readouterr()
    last = got.err.strip().splitlines()[-1]
    assert last == "eelenv compare: 1 row failed or could not be normalised: weak: junk " \
                   "(failed)", last
    assert "junk" in got.out and (out / "compare.json").exists()
    import json

    scores = json.loads((out / "compare.json").read_text())["scenes"]["weak"]["scores"]
    assert scores["junk"]["status"] == "failed" and scores["lqr"]["score"] > 0.5


def test_a_run_whose_scores_cannot_be_normalised_exits_1_naming_the_rows(tmp_path, capsys,
                                                                         monkeypatch):
    """No row failed, but the expert does not apply (made so here), so no score can be
    normalised: exit status 1, the unscored rows named (the expert's own row is n/a)."""
    import importlib

    from eelenv.baselines.controllers import NotApplicable

    refs = importlib.import_module("eelenv.baselines.references")

    def no_expert(*a, **k):
        raise NotApplicable("made inapplicable by the test")

    monkeypatch.setattr(refs, "expert_controller", no_expert)  # build_controller's
    assert main([*TINY_RUN, "--out", str(tmp_path / "out")]) == 1
    last = capsys.readouterr().err.strip().splitlines()[-1]
    head, _, rows = last.partition(": weak: ")
    assert head.startswith("eelenv compare: ") and "could not be normalised" in head, last
    named = dict(r.rsplit(" (", 1) for r in rows.split(", "))
    assert named.get("passive") == "not normalised)" and named.get("lqr") == "not normalised)"
    assert "expert" not in named  # n/a: it does not apply, which is not a failure


def test_one_scenes_rows_print_as_the_leaderboard_prints_them():
    """scene_rows: a row per label, its score as the leaderboard prints it, cost rate and
    survival; a failed row shows its status; an unknown scene or label is an error
    naming it."""
    from eelenv.baselines.report import scene_rows

    ok = {"status": "ok", "score": 0.71684, "score_ci": [0.55211, 0.87944],
          "cost_rate": 1.12654, "survival": 0.9375}
    rep = {"scenes": {"switch": {"scores": {"ppo": ok, "mpc": {"status": "failed"}}}}}
    lines = scene_rows(rep, "switch", ("ppo", "mpc")).splitlines()
    assert lines[2] == f"| ppo | {score_text(ok)} | 1.127 | 0.94 |"
    assert lines[3] == "| mpc | failed | — | — |"
    ok["cost_actuation"] = 55.9321
    wide = scene_rows(rep, "switch", ("ppo", "mpc"), (("cost_actuation", "J_act"),))
    assert wide.splitlines()[0].endswith("| survival | J_act |")
    assert wide.splitlines()[2].endswith("| 0.94 | 55.93 |")
    assert wide.splitlines()[3] == "| mpc | failed | — | — | — |"
    with pytest.raises(ValueError, match="'reach'"):
        scene_rows(rep, "reach", ("ppo",))
    with pytest.raises(ValueError, match="'lqr'"):
        scene_rows(rep, "switch", ("lqr",))
