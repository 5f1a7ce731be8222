"""Hyperparameter search (eelenv.training.tune): the sampled entries of all five
algorithms are valid RL Zoo entries, a TD3 trial runs, and a study in SQLite is shared
by two worker processes, one killed."""

import os
import signal
import subprocess
import sys
import time

import pytest

optuna = pytest.importorskip("optuna")
pytest.importorskip("stable_baselines3")

from eelenv.training.config import parse_zoo  # noqa: E402
from eelenv.training.tune import ALGOS, sample_hyperparams, study_storage  # noqa: E402


@pytest.mark.parametrize("algo", ALGOS)
def test_every_sampled_entry_parses_as_an_rl_zoo_entry(algo):
    """Every algorithm's draws parse as RL Zoo entries of that algorithm, and the
    sampled values arrive where SB3 reads them."""
    from eelenv.policies import ALGOS as LOADABLE

    assert set(ALGOS) == set(LOADABLE)  # a sampler for every algorithm a run may use
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(12):
        trial = study.ask()
        entry = sample_hyperparams(trial, algo)
        spec = parse_zoo({**entry, "n_timesteps": 1000.0}, algo)
        assert spec.n_envs == entry["n_envs"] and spec.n_timesteps == 1000
        pk = spec.kwargs["policy_kwargs"]
        assert spec.kwargs["learning_rate"] == trial.params["learning_rate"]
        if algo == "td3":  # deterministic actor: Gaussian action noise, no log_std
            assert spec.action_noise == {"type": "normal",
                                         "std": trial.params["noise_std"]}
            assert spec.kwargs["policy_delay"] == trial.params["policy_delay"]
            assert "log_std_init" not in pk
        else:
            assert pk["log_std_init"] == pytest.approx(trial.params["log_std_init"],
                                                       abs=1e-4)
        if algo in ("ppo", "recurrentppo"):
            assert spec.kwargs["batch_size"] <= spec.kwargs["n_steps"] * spec.n_envs
            assert pk["net_arch"]["pi"] == ([] if trial.params["actor"] == "linear"
                                            else [64, 64])
        if algo == "recurrentppo":
            assert entry["policy"] == "MlpLstmPolicy"
            assert pk["lstm_hidden_size"] == trial.params["lstm_hidden_size"]
        if algo == "tqc":
            assert pk["n_quantiles"] == trial.params["n_quantiles"]
            assert (spec.kwargs["top_quantiles_to_drop_per_net"]
                    == trial.params["top_quantiles_to_drop_per_net"])
        study.tell(trial, 0.0)
    with pytest.raises(ValueError, match="algo"):
        sample_hyperparams(study.ask(), "ddpg")


def test_a_td3_trial_runs_at_a_tiny_budget(tmp_path, capsys):
    """tune's main runs one TD3 trial on a ladder rung in its SQLite study: the trial's
    YAML is keyed by the rung's id and is what the run trained with (its action noise),
    and the trial completes with the run's best validation cost as its value."""
    import yaml

    from eelenv.training.tune import main, summary

    out = tmp_path / "tune"
    url = f"sqlite:///{out / 'optuna.db'}"
    out.mkdir()
    # pin the draws that make 256 steps train at all (updates from step 100 on)
    study = optuna.create_study(study_name="td3-forward", storage=study_storage(url),
                                direction="minimize")
    study.enqueue_trial({"n_envs": 4, "learning_starts": 100, "gradient_steps": 1,
                         "batch_size": 64, "net_arch": "[64, 64]", "noise_std": 0.01},
                        skip_if_exists=False)
    code = main(["--algo", "td3", "--task", "GardenEelForward-v0", "--trials", "1",
                 "--timesteps", "256", "--eval-freq", "256", "--eval-episodes", "2",
                 "--out", str(out), "--storage", url, "--study", "td3-forward"])
    assert code == 0
    rep = summary(url, "td3-forward")
    printed = capsys.readouterr().out  # the end of the run names the best trial
    assert f"best trial 0: cost rate {rep['best']['value']:.4g}" in printed
    assert "noise_std=0.01" in printed and str(out / "trial-0" / "hyperparams.yml") in printed
    assert rep["states"] == {"COMPLETE": 1}
    assert rep["best"]["params"]["noise_std"] == 0.01
    doc = yaml.safe_load((out / "trial-0" / "hyperparams.yml").read_text())
    assert list(doc) == ["GardenEelForward-v0"]
    assert doc["GardenEelForward-v0"]["noise_std"] == 0.01
    run = out / "trial-0" / "run"
    import csv

    with open(run / "eval.csv", newline="") as f:
        vals = [float(r["val_cost_rate"]) for r in csv.DictReader(f) if r["val_cost_rate"]]
    assert rep["best"]["value"] == min(vals)


def _states(storage, name):
    st = optuna.load_study(study_name=name, storage=storage)
    return st.get_trials(deepcopy=False)


@pytest.mark.slow
def test_two_workers_share_a_sqlite_study_and_a_killed_workers_trial_is_retried(tmp_path):
    """Two worker processes run one SQLite study; one is killed (SIGKILL) while both
    have a trial running. The survivor marks the killed trial FAIL once its heartbeat
    is missing, runs it again (RetryHeartbeatStaleTrialCallback), and the study ends with its
    trials complete and none left RUNNING."""
    out = tmp_path / "tune"
    out.mkdir()
    url = f"sqlite:///{out / 'optuna.db'}"
    optuna.create_study(study_name="s", storage=study_storage(url, 1, 3),
                        direction="minimize")
    cmd = [sys.executable, "-m", "eelenv.training.tune", "--worker", "--study", "s",
           "--storage", url, "--out", str(out), "--trials", "3", "--timesteps", "1024",
           "--eval-freq", "1024", "--eval-episodes", "2", "--heartbeat", "1", "--grace", "3"]
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    a = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    b = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    c = None
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            # running, and past the first draw: a kill before it leaves no values for
            # the retry to keep (seen on a loaded machine)
            running = [t for t in _states(url, "s") if t.state.name == "RUNNING" and t.params]
            if len(running) >= 2:
                break
            time.sleep(0.2)
        else:
            pytest.fail("the two workers never ran trials side by side")
        os.kill(b.pid, signal.SIGKILL)
        killed_at = time.monotonic()
        b.wait(timeout=30)
        assert a.wait(timeout=600) == 0
        # Whether the survivor noticed the missing heartbeat depends on whether it
        # started another trial after the grace period (3 s); a worker that joins
        # later always does, before its first trial: fail, retry, run the retry.
        time.sleep(max(0.0, killed_at + 4.0 - time.monotonic()))
        c = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL,
                             stderr=subprocess.DEVNULL)
        assert c.wait(timeout=600) == 0
    finally:
        for p in (a, b, c):
            if p is not None and p.poll() is None:
                p.kill()
    trials = _states(url, "s")
    by_state = {}
    for t in trials:
        by_state.setdefault(t.state.name, []).append(t)
    assert "RUNNING" not in by_state and "WAITING" not in by_state
    assert len(by_state.get("COMPLETE", [])) >= 3
    failed = by_state.get("FAIL", [])
    assert len(failed) == 1
    from optuna.storages import RetryHeartbeatStaleTrialCallback as Retry

    retried = [t for t in trials if Retry.retried_trial_number(t) == failed[0].number]
    assert retried and retried[0].state.name == "COMPLETE"
    # The same hyperparameters, run again: the retry fixes every value the killed trial
    # had sampled. The kill can land before the sampler has drawn them all (seen: only
    # log_std_init), and then the retry draws the rest.
    assert failed[0].params and failed[0].params.items() <= retried[0].params.items()


@pytest.mark.skipif(not os.path.exists("/proc/self/stat"), reason="needs /proc")
def test_killing_the_parent_of_two_workers_ends_both(tmp_path, kill_parent_leaves_no_child):
    """kill -9 of ``tune --workers 2`` takes both worker processes with it (before: they
    ran on under PID 1, training, holding their run folders' locks)."""
    out = tmp_path / "tune"
    cmd = [sys.executable, "-m", "eelenv.training.tune", "--algo", "ppo", "--task", "forward",
           "--trials", "4", "--timesteps", "1e7", "--eval-freq", "1e7", "--out", str(out),
           "--workers", "2"]
    # the workers' command lines name the study's file; the parent's does not
    assert kill_parent_leaves_no_child(cmd, str(out / "optuna.db"), 2, tmp_path) == []


@pytest.mark.parametrize("flag, text", [("--timesteps", "nan"), ("--timesteps", "inf"),
                                        ("--timesteps", "1.5"), ("--timesteps", "0"),
                                        ("--timesteps", "1e30"),
                                        ("--eval-freq", "nan"), ("--eval-freq", "2.5"),
                                        ("--eval-episodes", "1"), ("--seed", "-1"),
                                        ("--seed", str(2**32))])
def test_a_step_count_that_is_not_a_whole_number_is_argparse_s_error(tmp_path, capsys, flag,
                                                                      text):
    """Before: nan and inf were tracebacks, 1.5 a 1-step trial recorded in the study, and
    1e30 was a run of 1e30 steps."""
    from eelenv.training.tune import main

    out = tmp_path / "tune"
    with pytest.raises(SystemExit) as e:
        main(["--algo", "ppo", "--task", "forward", "--trials", "1", "--timesteps", "256",
              "--out", str(out), flag, text])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"argument {flag}: " in err and repr(text) in err, err
    assert not out.exists()  # refused before anything was written


@pytest.mark.parametrize("url, why", [
    ("nonsense", "Could not parse"), ("nosuchdb://x/y", "nosuchdb"),
    ("postgresql+nosuchdriver://localhost/db", "nosuchdriver"),
    ("sqlite:////proc/nope/study.db", "unable to open")])
def test_a_bad_storage_url_or_a_missing_driver_is_one_line_naming_storage(tmp_path, capfd,
                                                                          url, why):
    """Before: a traceback from SQLAlchemy or Optuna."""
    code = subprocess.run([sys.executable, "-m", "eelenv.training.tune", "--task", "forward",
                           "--out", str(tmp_path / "tune"), "--storage", url],
                          capture_output=True, text=True, timeout=120)
    assert code.returncode == 2, code.stderr
    assert "Traceback" not in code.stderr
    lines = code.stderr.strip().splitlines()
    assert len(lines) == 1 and "--storage" in lines[0] and why in lines[0], code.stderr


def test_a_driver_that_is_not_installed_is_named(tmp_path, capsys):
    """A PostgreSQL URL without its driver (psycopg2) says so in the one line, naming
    the missing module (Optuna's own message does not)."""
    import importlib.util

    from eelenv.training.tune import main

    if importlib.util.find_spec("psycopg2") is not None:
        pytest.skip("psycopg2 is installed here")
    with pytest.raises(SystemExit) as e:
        main(["--task", "forward", "--out", str(tmp_path / "tune"),
              "--storage", "postgresql+psycopg2://localhost/db"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--storage" in err[0] and "psycopg2" in err[0], err


@pytest.mark.slow
def test_workers_on_a_dask_cluster_share_the_study_and_a_killed_workers_trial_is_retried(
        tmp_path, processes):
    """--scheduler: each study worker is a task on the cluster (two Dask workers, two
    study workers). SIGKILL the Dask worker running a trial: its study worker dies with
    it, the scheduler runs the task again, the killed trial is marked FAIL by its missing
    heartbeat and retried, and the study ends with its trials complete, none RUNNING;
    the best trial is printed."""
    pytest.importorskip("distributed")
    from distributed import LocalCluster

    out = tmp_path / "tune"
    url = f"sqlite:///{out / 'optuna.db'}"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster:
        cmd = [sys.executable, "-m", "eelenv.training.tune", "--algo", "ppo", "--task",
               "forward", "--trials", "3", "--timesteps", "1024", "--eval-freq", "1024",
               "--eval-episodes", "2", "--heartbeat", "1", "--grace", "3", "--out", str(out),
               "--scheduler", cluster.scheduler_address]
        proc = subprocess.Popen(cmd, env=env, start_new_session=True, text=True,
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        try:
            deadline = time.monotonic() + 300
            while time.monotonic() < deadline:
                # both study workers in a trial, past its first draw: whichever is
                # killed, a trial dies with it. The study exists once a study worker
                # runs (tune creates it first); reading the file before then would race
                # tune's own creation of its tables.
                if not [c for _, _, c in processes()
                        if "eelenv.training.tune" in c and "--worker" in c]:
                    time.sleep(0.2)
                    continue
                trials = _states(url, "ppo-forward")
                if len([t for t in trials if t.state.name == "RUNNING" and t.params]) >= 2:
                    break
                time.sleep(0.2)
            else:
                pytest.fail("no trial ran on the cluster in 300 s")
            workers = [(pid, ppid) for pid, ppid, c in processes()
                       if "eelenv.training.tune" in c and "--worker" in c]
            assert workers, "the study workers are not the cluster's children"
            study_pid, dask_pid = workers[0]
            os.kill(dask_pid, signal.SIGKILL)
            text, _ = proc.communicate(timeout=900)
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 0, text[-3000:]
    trials = _states(url, "ppo-forward")
    states = [t.state.name for t in trials]
    assert "RUNNING" not in states and states.count("COMPLETE") >= 3, states
    assert "FAIL" in states, states  # the killed trial, failed by its missing heartbeat
    assert study_pid not in {pid for pid, _, _ in processes()}
    assert "best" in text.lower()
