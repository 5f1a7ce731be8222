"""The sweep runner: resume without recomputation, corrupt records, Dask = local."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from eelenv.sweeps import Journal, Line, load_records, run_sweep

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent


# Top-level tasks, importable by worker processes as ``test_sweeps:<name>``.
def square(x: float, calls: str | None = None, delay: float = 0.0,
           fail_if: str | None = None) -> dict:
    """x² with a call log (one line per start), an optional delay and failure flag."""
    if calls:
        with open(calls, "a") as f:
            f.write(f"{x!r}\n")
    if fail_if and os.path.exists(fail_if):
        raise RuntimeError(f"asked to fail at x={x}")
    time.sleep(delay)
    return {"x": x, "y": x * x, "points": [x, 2 * x]}


def _lines(n: int, **kw) -> list[Line]:
    return [Line(key=f"sq/{i}", task="test_sweeps:square", params={"x": float(i), **kw})
            for i in range(n)]


def _calls(path: Path) -> list[float]:
    return [float(s) for s in path.read_text().split()] if path.exists() else []


def test_serial_results_in_line_order(tmp_path: Path) -> None:
    res = run_sweep(_lines(5), out=tmp_path / "a.jsonl", workers=1, progress=False)
    assert res.ok and len(res.computed) == 5 and not res.reused
    assert list(res.records) == [f"sq/{i}" for i in range(5)]
    assert [res[f"sq/{i}"]["y"] for i in range(5)] == [0.0, 1.0, 4.0, 9.0, 16.0]
    assert len(load_records(tmp_path / "a.jsonl")) == 5


def test_rerun_reuses_and_changed_params_recompute(tmp_path: Path) -> None:
    out, calls = tmp_path / "a.jsonl", tmp_path / "calls.txt"
    run_sweep(_lines(4, calls=str(calls)), out=out, workers=1, progress=False)
    res = run_sweep(_lines(4, calls=str(calls)), out=out, workers=1, progress=False)
    assert res.computed == [] and len(res.reused) == 4
    assert len(_calls(calls)) == 4  # nothing ran twice
    # Same key, different params: the old record is stale and the line reruns.
    changed = _lines(4, calls=str(calls))
    changed[2] = Line(key="sq/2", task="test_sweeps:square",
                      params={"x": 7.0, "calls": str(calls)})
    res = run_sweep(changed, out=out, workers=1, progress=False)
    assert res.computed == ["sq/2"] and res["sq/2"]["y"] == 49.0


def test_failed_lines_are_journalled_and_retried(tmp_path: Path) -> None:
    out, calls, flag = tmp_path / "a.jsonl", tmp_path / "calls.txt", tmp_path / "fail"
    lines = _lines(3, calls=str(calls))
    lines[1] = Line(key="sq/1", task="test_sweeps:square",
                    params={"x": 1.0, "calls": str(calls), "fail_if": str(flag)})
    flag.touch()
    res = run_sweep(lines, out=out, workers=2, progress=False)
    assert res.failed == ["sq/1"] and not res.ok
    assert "asked to fail" in res.records["sq/1"]["traceback"]
    with pytest.raises(KeyError, match="failed"):
        res["sq/1"]
    flag.unlink()
    res = run_sweep(lines, out=out, workers=2, progress=False)
    assert res.ok and res.computed == ["sq/1"] and res["sq/1"]["y"] == 1.0
    assert sorted(_calls(calls)) == [0.0, 1.0, 1.0, 2.0]


def test_killed_sweep_resumes_without_recomputation(tmp_path: Path) -> None:
    """SIGKILL a running sweep, add a half-written record, rerun: the same result."""
    out, calls = tmp_path / "a.jsonl", tmp_path / "calls.txt"
    n = 10
    script = (
        "import sys; from test_sweeps import _lines; from eelenv.sweeps import run_sweep; "
        f"run_sweep(_lines({n}, calls={str(calls)!r}, delay=0.5), out={str(out)!r}, "
        "workers=2, progress=False)"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), str(ROOT)])}
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, cwd=tmp_path,
                            start_new_session=True)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            if out.exists() and out.read_bytes().count(b"\n") >= 2:
                break
            time.sleep(0.05)
        else:
            pytest.fail("the sweep never journalled two lines")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the sweep we started and its workers
        proc.wait(timeout=30)
    done_before = set(load_records(out))
    assert 2 <= len(done_before) < n
    with open(out, "ab") as f:  # a record cut off mid-write
        f.write(b'{"key":"sq/7","fingerprint":"0123","status":"ok","resu')
    with pytest.warns(RuntimeWarning, match="corrupt"):
        res = run_sweep(_lines(n, calls=str(calls), delay=0.5), out=out, workers=2,
                        progress=False)
    assert res.ok
    assert set(res.reused) == done_before
    assert set(res.computed) == {f"sq/{i}" for i in range(n)} - done_before
    started = _calls(calls)
    for key in done_before:  # finished lines ran exactly once
        assert started.count(float(key.split("/")[1])) == 1
    fresh = run_sweep(_lines(n, delay=0.0), out=tmp_path / "fresh.jsonl", workers=1,
                      progress=False)
    assert {k: r["y"] for k, r in res.results.items()} == \
        {k: r["y"] for k, r in fresh.results.items()}
    # The file is readable again: the garbage line is skipped, the rest is intact.
    with pytest.warns(RuntimeWarning, match="1 corrupt"):
        assert len(load_records(out)) == n


def test_corrupt_record_in_the_middle_is_skipped(tmp_path: Path) -> None:
    out = tmp_path / "a.jsonl"
    run_sweep(_lines(2), out=out, workers=1, progress=False)
    text = out.read_text().splitlines()
    out.write_text(text[0] + "\n" + "{not json\n" + text[1] + "\n")
    with pytest.warns(RuntimeWarning):
        res = run_sweep(_lines(3), out=out, workers=1, progress=False)
    assert res.computed == ["sq/2"]
    assert all(json.loads(s) for s in out.read_text().splitlines() if s.startswith('{"'))


def test_progress_bar_is_optional(tmp_path: Path, capsys: pytest.CaptureFixture,
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    run_sweep(_lines(2), out=tmp_path / "a.jsonl", workers=1, progress=False)
    assert capsys.readouterr().err == ""
    # stderr is no terminal here: no bar (eelenv.progress) unless forced, and then
    # only after eelenv.progress.DELAY seconds (0 here).
    run_sweep(_lines(3), out=tmp_path / "c.jsonl", workers=1, progress=True, desc="demo")
    assert capsys.readouterr().err == ""
    monkeypatch.setenv("EELENV_PROGRESS", "1")
    monkeypatch.setattr("eelenv.progress.DELAY", 0.0)
    run_sweep(_lines(3), out=tmp_path / "b.jsonl", workers=1, progress=True, desc="demo")
    err = capsys.readouterr().err
    assert "demo" in err and "3/3" in err


def test_dask_local_cluster_matches_local(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    local = run_sweep(_lines(4), out=tmp_path / "local.jsonl", workers=2, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        # The address string: exactly what a remote cluster is given.
        res = run_sweep(_lines(4), out=tmp_path / "dask.jsonl",
                        scheduler=cluster.scheduler_address, progress=False)
        assert res.ok and len(res.computed) == 4
        again = run_sweep(_lines(4), out=tmp_path / "dask.jsonl",
                          scheduler=cluster.scheduler_address, progress=False)
        assert again.computed == []
    assert res.results == local.results
    workers = {r["worker"] for r in res.records.values()}
    assert all(w.split(":")[1] != str(os.getpid()) for w in workers)


def test_bad_arguments(tmp_path: Path) -> None:
    out = tmp_path / "a.jsonl"
    for w in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="workers"):
            run_sweep(_lines(1), out=out, workers=w)
    with pytest.raises(ValueError, match="duplicate key 'sq/0'"):
        run_sweep(_lines(1) + _lines(1), out=out)
    with pytest.raises(ValueError, match="scheduler"):
        run_sweep(_lines(1), out=out, scheduler=42)
    with pytest.raises(ValueError, match="top-level"):
        Line(key="k", task=lambda: 1)
    with pytest.raises(ValueError, match="module:function"):
        Line(key="k", task="square")
    with pytest.raises(ValueError, match="JSON"):
        Line(key="k", task="test_sweeps:square", params={"x": object()})
    with pytest.raises(ValueError, match="key"):
        Line(key="", task="test_sweeps:square")
    held = Journal(out)
    try:
        with pytest.raises(ValueError, match="another sweep"):
            run_sweep(_lines(1), out=out, workers=1, progress=False)
    finally:
        held.close()


def test_local_pool_from_piped_script(tmp_path: Path) -> None:
    """Code piped to ``python -`` has a __main__ no fresh process can re-import."""
    out = tmp_path / "a.jsonl"
    script = (
        "from eelenv.sweeps import run_sweep; from test_sweeps import _lines\n"
        f"res = run_sweep(_lines(3), out={str(out)!r}, workers=2, progress=False)\n"
        "assert res.ok, res.records\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), str(ROOT)])}
    done = subprocess.run([sys.executable, "-"], input=script, text=True, env=env,
                          cwd=tmp_path, capture_output=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert len(load_records(out)) == 3


# -- integrity and orphans ---------------------------------------------------------------
def spin(x: float, calls: str, seconds: float) -> dict:
    """Burn CPU in Python for ``seconds`` (a worker that never waits on anything)."""
    with open(calls, "a") as f:
        f.write(f"{x!r}\n")
    t_end = time.monotonic() + seconds
    n = 0
    while time.monotonic() < t_end:
        n += 1
    return {"x": x, "n": n}


def test_edited_or_null_records_are_recomputed_with_a_warning(tmp_path: Path) -> None:
    out, calls = tmp_path / "a.jsonl", tmp_path / "calls.txt"
    run_sweep(_lines(3, calls=str(calls)), out=out, workers=1, progress=False)
    recs = [json.loads(s) for s in out.read_text().splitlines()]
    assert all(len(r["sha256"]) == 64 for r in recs)
    recs[0]["result"]["y"] = 123.0  # a valid key, a wrong result
    recs[1]["result"] = None        # "result": null
    out.write_text("".join(json.dumps(r) + "\n" for r in recs))
    with pytest.warns(RuntimeWarning, match=r"last record of 2 line\(s\): its content hash"):
        assert set(load_records(out)) == {"sq/2"}
    with pytest.warns(RuntimeWarning, match="sha256.*sq/0"):
        res = run_sweep(_lines(3, calls=str(calls)), out=out, workers=1, progress=False)
    assert sorted(res.computed) == ["sq/0", "sq/1"] and res.reused == ["sq/2"]
    assert [res[f"sq/{i}"]["y"] for i in range(3)] == [0.0, 1.0, 4.0]
    assert _calls(calls) == [0.0, 1.0, 2.0, 0.0, 1.0]
    # The recomputed records verify: a third run reuses everything, silently.
    import warnings as _w

    with _w.catch_warnings():
        _w.simplefilter("error")
        again = run_sweep(_lines(3, calls=str(calls)), out=out, workers=1, progress=False)
    assert again.computed == [] and len(again.reused) == 3


def _session(sid: int) -> set[int]:
    """PIDs of the live (non-zombie) processes in session ``sid`` (Linux /proc)."""
    pids = set()
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
        except OSError:
            continue
        fields = stat[stat.rindex(")") + 2:].split()
        if fields[0] != "Z" and int(fields[3]) == sid:  # state, ppid, pgrp, session
            pids.add(int(d.name))
    return pids


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_kill_9_of_the_sweep_leaves_no_process_behind(tmp_path: Path) -> None:
    """SIGKILL only the sweep process while both workers burn CPU: its workers, the
    forkserver and the resource tracker must all be gone within seconds."""
    out, calls = tmp_path / "a.jsonl", tmp_path / "calls.txt"
    script = (
        "from eelenv.sweeps import Line, run_sweep\n"
        f"lines = [Line(key=f's/{{i}}', task='test_sweeps:spin', params={{'x': float(i), "
        f"'calls': {str(calls)!r}, 'seconds': 120.0}}) for i in range(4)]\n"
        f"run_sweep(lines, out={str(out)!r}, workers=2, progress=False)\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(HERE), str(ROOT)])}
    proc = subprocess.Popen([sys.executable, "-c", script], env=env, cwd=tmp_path,
                            start_new_session=True)
    sid = proc.pid
    try:
        deadline = time.monotonic() + 90
        while len(_calls(calls)) < 2 and time.monotonic() < deadline:
            assert proc.poll() is None, "the sweep exited early"
            time.sleep(0.1)
        assert len(_calls(calls)) == 2, "the workers never started"
        children = _session(sid) - {proc.pid}
        assert len(children) >= 3, children  # two workers + forkserver (+ tracker)
        _kill_parent_and_expect_nothing_left(proc, sid)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(sid, signal.SIGKILL)  # the session we started, if anything is left


def _kill_parent_and_expect_nothing_left(proc: subprocess.Popen, sid: int) -> None:
    """SIGKILL the sweep's parent only; within 20 s nothing of its session is left."""
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    deadline = time.monotonic() + 20
    while _session(sid) and time.monotonic() < deadline:
        time.sleep(0.1)
    left = _session(sid)
    assert not left, f"still running after the sweep was killed: {sorted(left)}"


@pytest.mark.slow
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_kill_9_of_eelenv_sweep_leaves_no_process_behind(tmp_path: Path) -> None:
    """The issue's case: ``eelenv sweep feasibility --workers 2`` (workers inside Ipopt
    solves), its parent killed by SIGKILL: nothing of it survives."""
    pytest.importorskip("casadi")
    proc = subprocess.Popen([sys.executable, "-m", "eelenv", "sweep", "feasibility",
                             "--workers", "2", "--out", str(tmp_path / "f.jsonl"),
                             "--no-progress"],
                            cwd=tmp_path, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    sid = proc.pid
    try:
        deadline = time.monotonic() + 120
        while len(_session(sid) - {proc.pid}) < 3 and time.monotonic() < deadline:
            assert proc.poll() is None, "the sweep exited early"
            time.sleep(0.2)
        time.sleep(3.0)  # the workers are now solving
        assert len(_session(sid) - {proc.pid}) >= 3
        _kill_parent_and_expect_nothing_left(proc, sid)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(sid, signal.SIGKILL)


# -- the journal's path ------------------------------------------------------------------
@pytest.mark.parametrize("text", [
    "# notes\n\nsome prose\n",
    "\n\n[1, 2, 3]\n",
    '{"not": "a journal record"}\n',
    "key,fingerprint\n",
    '{"key": "sq/0", "fingerprint": "0123"}\n# notes follow\nprose\n',
])
def test_an_existing_file_that_is_not_a_journal_is_refused(tmp_path: Path, text: str) -> None:
    """An existing notes.md got two JSON lines appended. A file with a non-empty line
    that is not a journal record (the first line or a later one) is refused, naming it,
    before any line runs."""
    out, calls = tmp_path / "notes.md", tmp_path / "calls.txt"
    out.write_text(text)
    with pytest.raises(ValueError, match=rf"out={str(out)!r}.* is not a sweep journal"):
        run_sweep(_lines(2, calls=str(calls)), out=out, workers=1, progress=False)
    assert out.read_text() == text and not calls.exists()


def test_a_symlink_or_a_folder_is_refused_as_a_journal(tmp_path: Path) -> None:
    calls = tmp_path / "calls.txt"
    target = tmp_path / "elsewhere.jsonl"
    run_sweep(_lines(1), out=target, workers=1, progress=False)  # a journal, even
    before = target.read_bytes()
    link = tmp_path / "link.jsonl"
    link.symlink_to(target)
    with pytest.raises(ValueError, match=rf"out={str(link)!r} is a symbolic link"):
        run_sweep(_lines(2, calls=str(calls)), out=link, workers=1, progress=False)
    dangling = tmp_path / "dangling.jsonl"
    dangling.symlink_to(tmp_path / "nowhere.jsonl")
    with pytest.raises(ValueError, match="is a symbolic link"):
        run_sweep(_lines(2, calls=str(calls)), out=dangling, workers=1, progress=False)
    assert not (tmp_path / "nowhere.jsonl").exists()
    with pytest.raises(ValueError, match=rf"out={str(tmp_path)!r} is not a file"):
        run_sweep(_lines(2, calls=str(calls)), out=tmp_path, workers=1, progress=False)
    assert target.read_bytes() == before and not calls.exists()


def test_journals_are_still_accepted(tmp_path: Path) -> None:
    """An empty file, a journal, and one whose only record was cut off by a kill."""
    out = tmp_path / "a.jsonl"
    out.write_text("")
    assert run_sweep(_lines(2), out=out, workers=1, progress=False).ok
    assert run_sweep(_lines(3), out=out, workers=1, progress=False).computed == ["sq/2"]
    cut = tmp_path / "cut.jsonl"
    cut.write_bytes(b'\n{"key":"sq/0","fingerprint":"0123","status":"ok","resu')
    with pytest.warns(RuntimeWarning, match="corrupt"):
        res = run_sweep(_lines(2), out=cut, workers=1, progress=False)
    assert sorted(res.computed) == ["sq/0", "sq/1"]
    # a record cut off by a kill inside a journal that later runs appended to
    inner = tmp_path / "inner.jsonl"
    run_sweep(_lines(1), out=inner, workers=1, progress=False)
    inner.write_bytes(b'{"key":"sq/9","fingerprint":"01","sta\n' + inner.read_bytes())
    with pytest.warns(RuntimeWarning, match="corrupt"):
        res = run_sweep(_lines(2), out=inner, workers=1, progress=False)
    assert res.computed == ["sq/1"]
