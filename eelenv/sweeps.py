"""Resumable, parallel sweeps: run independent *lines* of work locally or on Dask.

A sweep is a list of :class:`Line` s. Each line is one warm-started continuation
(for example one upward drag sweep of the optimal posture): points within a line are
sequential, lines are independent and run in parallel. A line is a small picklable
spec — a stable ``key``, an importable top-level ``task`` (``"module:function"``) and
JSON-serialisable keyword ``params`` — so the same line runs in a local process pool
or on a Dask distributed cluster.

Results go to a JSON Lines journal, one record per finished line, appended by the
parent process with ``flush`` + ``fsync``. Rerunning the same sweep on the same file
resumes: a line whose key *and* fingerprint (a hash of its task and params) are
already in the journal with status ``"ok"`` is not recomputed. A half-written
trailing record (the process was killed mid-write) is skipped, never a crash, and the
next append starts on a fresh line. Lines that raised are journalled with status
``"error"`` and their traceback, and are retried on the next run.

The journal is written only where it is named: ``out`` must be a new (or empty) file or
a journal (its first non-empty line a record); a symbolic link, a folder or another
file (notes, a CSV) is a ``ValueError`` naming it, before any line runs.

Every record carries a ``sha256`` of its own canonical JSON: a record edited or
damaged after it was written (a changed result, ``"result": null``) fails the check,
is skipped with a :class:`RuntimeWarning` and its line is recomputed. Worker
processes exit when the sweep process dies (even by ``kill -9``): nothing is left
running.

Example
-------
With ``def square(x): return {"y": x * x}`` in an importable module ``mytasks``:

>>> lines = [Line(key=f"sq/{i}", task="mytasks:square", params={"x": float(i)})
...          for i in range(4)]
>>> res = run_sweep(lines, out="sq.jsonl", progress=False)  # doctest: +SKIP
>>> res["sq/3"]  # doctest: +SKIP
{'y': 9.0}
>>> res = run_sweep(lines, out="sq.jsonl")  # doctest: +SKIP  (rerun: nothing recomputed)
>>> res.reused  # doctest: +SKIP
['sq/0', 'sq/1', 'sq/2', 'sq/3']

Records hold floats as JSON numbers; ``NaN`` and ``Infinity`` are written as the
(non-strict) JSON tokens Python's :mod:`json` reads back.
"""

from __future__ import annotations

import concurrent.futures as cf
import datetime as _dt
import hashlib
import importlib
import json
import math
import os
import re
import socket
import time
import traceback
import warnings
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .validation import check_int
from .workers import die_with_parent, executor

__all__ = ["Journal", "Line", "SweepResult", "check_journal", "die_with_parent", "executor",
           "load_records", "run_sweep", "to_jsonable"]


# ----------------------------------------------------------------------------------
# JSON encoding
# ----------------------------------------------------------------------------------
def to_jsonable(obj: Any) -> Any:
    """Convert NumPy arrays and scalars (and tuples) to plain JSON-able Python.

    Complex numbers become ``[re, im]`` pairs. Used by the journal; task functions
    may call it on their results too.
    """
    if isinstance(obj, Mapping):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, (str, bool, int, float)) or obj is None:
        return obj
    if isinstance(obj, complex):
        return [obj.real, obj.imag]
    tolist = getattr(obj, "tolist", None)  # NumPy arrays and scalars
    if callable(tolist):
        return to_jsonable(tolist())
    raise TypeError(f"cannot store a {type(obj).__name__} in a sweep record: {obj!r}")


def _dumps(obj: Any) -> str:
    return json.dumps(to_jsonable(obj), allow_nan=True, ensure_ascii=False,
                      separators=(",", ":"))


def _record_hash(rec: Mapping[str, Any]) -> str:
    """SHA-256 of a record's canonical JSON (keys sorted), without its ``sha256``."""
    body = {k: v for k, v in rec.items() if k != "sha256"}
    blob = json.dumps(body, sort_keys=True, allow_nan=True, ensure_ascii=False,
                      separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def _sealed(record: Mapping[str, Any]) -> dict[str, Any]:
    """The record as JSON reads it back, with its ``sha256``."""
    rec = json.loads(_dumps(record))
    rec.pop("sha256", None)
    rec["sha256"] = _record_hash(rec)
    return rec


# ----------------------------------------------------------------------------------
# Lines
# ----------------------------------------------------------------------------------
def _task_name(task: str | Callable[..., Any]) -> str:
    if isinstance(task, str):
        module, sep, name = task.partition(":")
        if not sep or not module or not name:
            raise ValueError(f"task must be 'module:function', got {task!r}")
        return task
    if not callable(task):
        raise ValueError(f"task must be a callable or 'module:function', got {task!r}")
    module = getattr(task, "__module__", None)
    qual = getattr(task, "__qualname__", "")
    if not module or not qual or "<" in qual or module == "__main__":
        raise ValueError(f"task must be a top-level function importable by worker "
                         f"processes, got {task!r} (module {module!r}, name {qual!r})")
    return f"{module}:{qual}"


def _resolve(task: str) -> Callable[..., Any]:
    module, _, name = task.partition(":")
    obj: Any = importlib.import_module(module)
    for part in name.split("."):
        obj = getattr(obj, part)
    return obj


@dataclass(frozen=True)
class Line:
    """One independent unit of work: ``task(**params)``.

    Parameters
    ----------
    key : str
        Stable, unique name of the line within its sweep (e.g. ``"branches/up"``).
    task : str or callable
        A top-level function, or its ``"module:function"`` path; it is stored as the
        path so the line pickles cheaply and resolves on any worker.
    params : mapping
        Keyword arguments; must be JSON-serialisable (NumPy values are converted).
        Together with ``task`` they define the line's :attr:`fingerprint`.
    """

    key: str
    task: str
    params: Mapping[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not isinstance(self.key, str) or not self.key:
            raise ValueError(f"key must be a non-empty string, got {self.key!r}")
        object.__setattr__(self, "task", _task_name(self.task))
        if not isinstance(self.params, Mapping):
            raise ValueError(f"params must be a mapping, got {type(self.params).__name__}")
        try:
            params = json.loads(_dumps(dict(self.params)))
        except TypeError as e:
            raise ValueError(f"params of line {self.key!r} must be JSON-serialisable: {e}"
                             ) from None
        object.__setattr__(self, "params", params)

    @property
    def fingerprint(self) -> str:
        """SHA-256 (first 16 hex digits) of the task and params, canonically encoded."""
        blob = json.dumps({"task": self.task, "params": self.params}, sort_keys=True,
                          allow_nan=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()[:16]

    def run(self) -> Any:
        """Run the task in this process and return its (JSON-able) result."""
        return to_jsonable(_resolve(self.task)(**self.params))


def _execute(line: Line) -> dict[str, Any]:
    """Worker entry point: run one line and return its journal record (never raises)."""
    t0 = time.perf_counter()
    record: dict[str, Any] = {"key": line.key, "fingerprint": line.fingerprint,
                              "task": line.task, "params": line.params}
    try:
        record["result"] = line.run()
        record["status"] = "ok"
    except Exception as e:  # noqa: BLE001 - reported in the record, retried on rerun
        record["status"] = "error"
        record["error"] = f"{type(e).__name__}: {e}"
        record["traceback"] = traceback.format_exc()
    record["elapsed"] = time.perf_counter() - t0
    record["worker"] = f"{socket.gethostname()}:{os.getpid()}"
    record["finished"] = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    return record


# ----------------------------------------------------------------------------------
# The journal
# ----------------------------------------------------------------------------------
def _read_records(path: Path) -> tuple[dict[str, dict[str, Any]], int, list[str]]:
    """``({key: record}, corrupt, unverified)``: records that are not JSON objects
    with a key are counted as corrupt; records whose ``sha256`` is missing or does
    not match their content are left out, and the keys whose last record is such a
    one are listed (a later valid record of the key supersedes a failed one)."""
    records: dict[str, dict[str, Any]] = {}
    bad = 0
    failed_last: dict[str, bool] = {}
    if not path.exists():
        return records, bad, []
    with open(path, "rb") as f:
        for raw in f:
            text = raw.strip()
            if not text:
                continue
            try:
                rec = json.loads(text)
            except (json.JSONDecodeError, UnicodeDecodeError):
                bad += 1
                continue
            if not isinstance(rec, dict) or not isinstance(rec.get("key"), str):
                bad += 1
                continue
            if rec.get("sha256") != _record_hash(rec):
                failed_last[rec["key"]] = True
                continue
            failed_last[rec["key"]] = False
            records[rec["key"]] = rec  # the last (valid) record of a key wins
    return records, bad, [k for k, failed in failed_last.items() if failed]


def _warn_skipped(path: Path, bad: int, unverified: list[str], what: str) -> None:
    if bad:
        warnings.warn(f"{path}: skipped {bad} corrupt record(s){what}", RuntimeWarning,
                      stacklevel=3)
    if unverified:
        keys = sorted(unverified)
        warnings.warn(f"{path}: skipped the last record of {len(keys)} line(s): its content hash "
                      f"(sha256) is missing or does not match (edited or damaged; keys "
                      f"{keys[:5]}){what}", RuntimeWarning, stacklevel=3)


def load_records(path: str | os.PathLike[str]) -> dict[str, dict[str, Any]]:
    """Read a sweep journal: ``{key: record}``, the last valid record of each key winning.

    Corrupt records (a half-written trailing line after a kill) and records whose
    content hash fails (edited or damaged) are skipped with a :class:`RuntimeWarning`.
    """
    records, bad, unverified = _read_records(Path(path))
    _warn_skipped(Path(path), bad, unverified, "")
    return records


#: How a journal record's line starts (``_dumps`` of a record: ``key`` first); a first
#: record cut off by a kill is recognised by it.
_RECORD_START = re.compile(rb'^\{\s*"key"\s*:')


def _is_record(line: bytes) -> bool:
    """Whether ``line`` (stripped) is a journal record: a JSON object with a string
    ``key`` and a ``fingerprint`` (its hash is checked when the journal is read)."""
    try:
        rec = json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return False
    return isinstance(rec, dict) and isinstance(rec.get("key"), str) and "fingerprint" in rec


def _is_torn_record(line: bytes) -> bool:
    """Whether ``line`` is the start of a record cut off by a kill: a record's start
    that is not whole JSON (a whole object without a record's fields is another file)."""
    if _RECORD_START.match(line) is None:
        return False
    try:
        json.loads(line)
    except (json.JSONDecodeError, UnicodeDecodeError):
        return True
    return False


def check_journal(path: Path) -> None:
    """Refuse an ``out`` that is not a journal to append to, before any work.

    A symbolic link (followed, it would write where the link leads), anything but a
    regular file, or an existing file whose first non-empty line is not a journal
    record (:func:`_is_record`) nor the start of one cut off by a kill, or with a later
    line that is not even a JSON object's start (a damaged record is skipped and its
    line rerun when the journal is read; prose is not a journal) is a ``ValueError``
    naming the path. A missing or empty file is a new journal.
    """
    if path.is_symlink():
        raise ValueError(f"out={str(path)!r} is a symbolic link: a journal is written "
                         "where it is named; give the file itself")
    if not path.exists():
        return
    if not path.is_file():
        raise ValueError(f"out={str(path)!r} is not a file")
    first = True
    with open(path, "rb") as f:
        for number, raw in enumerate(f, 1):
            line = raw.strip()
            if not line:
                continue
            ok = (_is_record(line) or _is_torn_record(line) if first
                  else line.startswith(b"{"))
            if not ok:
                raise ValueError(f"out={str(path)!r} is not a sweep journal (its line "
                                 f"{number} is not a record of one): give a new file or "
                                 "a journal")
            first = False


class Journal:
    """Append-only JSON Lines file, locked against a second writer; the path must be a
    journal or new (:func:`check_journal`)."""

    def __init__(self, path: Path) -> None:
        from .io import open_locked

        self.path = path
        check_journal(path)
        self.fd = open_locked(path, f"out={str(path)!r} is being written by another sweep",
                              append=True)
        if not os.path.samestat(os.fstat(self.fd), os.lstat(path)):  # replaced meanwhile
            os.close(self.fd)
            raise ValueError(f"out={str(path)!r} is a symbolic link: a journal is written "
                             "where it is named; give the file itself")
        # A killed writer may have left a partial last line: start a fresh one so
        # the next record is not glued to the garbage.
        size = os.fstat(self.fd).st_size
        if size:
            os.lseek(self.fd, size - 1, os.SEEK_SET)
            if os.read(self.fd, 1) != b"\n":
                self._write(b"\n")

    def _write(self, data: bytes) -> None:
        view = memoryview(data)
        while view:
            n = os.write(self.fd, view)
            view = view[n:]
        os.fsync(self.fd)

    def append(self, record: Mapping[str, Any]) -> None:
        self._write((_dumps(_sealed(record)) + "\n").encode())

    def close(self) -> None:
        os.close(self.fd)  # closing releases the lock


# ----------------------------------------------------------------------------------
# The runner
# ----------------------------------------------------------------------------------
@dataclass
class SweepResult:
    """What :func:`run_sweep` did.

    Attributes
    ----------
    records : dict
        ``{key: record}`` for every line, in the order the lines were given. A record
        has ``key, fingerprint, task, params, status ("ok" | "error"), result`` (or
        ``error`` and ``traceback``), ``elapsed`` (s), ``worker`` and ``finished``.
    computed : list of str
        Keys run in this call.
    reused : list of str
        Keys found finished in the journal and not recomputed.
    failed : list of str
        Keys whose task raised (their records hold the traceback).
    out : Path
    elapsed : float
        Wall time of the call (s).
    """

    records: dict[str, dict[str, Any]]
    computed: list[str]
    reused: list[str]
    failed: list[str]
    out: Path
    elapsed: float = 0.0

    @property
    def ok(self) -> bool:
        return not self.failed

    @property
    def results(self) -> dict[str, Any]:
        """``{key: result}`` of the lines that finished."""
        return {k: r["result"] for k, r in self.records.items() if r.get("status") == "ok"}

    def __getitem__(self, key: str) -> Any:
        rec = self.records[key]
        if rec.get("status") != "ok":
            raise KeyError(f"line {key!r} failed: {rec.get('error')}")
        return rec["result"]


def _check_lines(lines: Iterable[Line]) -> list[Line]:
    out = list(lines)
    seen: set[str] = set()
    for ln in out:
        if not isinstance(ln, Line):
            raise ValueError(f"lines must hold Line objects, got {type(ln).__name__}")
        if ln.key in seen:
            raise ValueError(f"lines: duplicate key {ln.key!r}")
        seen.add(ln.key)
    return out


def run_sweep(lines: Sequence[Line] | Iterable[Line], *, out: str | os.PathLike[str],
              scheduler: Any = None, workers: int | None = None, progress: bool = True,
              retry_errors: bool = True, desc: str | None = None) -> SweepResult:
    """Run the lines in parallel, journalling each finished line; resume if rerun.

    Parameters
    ----------
    lines : sequence of Line
        Independent units of work with unique keys.
    out : path
        JSON Lines journal. Existing ``"ok"`` records with the same key and
        fingerprint are reused, not recomputed; everything else runs and is appended
        as it finishes (``flush`` + ``fsync``), so a killed sweep loses at most the
        lines that were running.
    scheduler : str or distributed.Client, optional
        Address of a Dask distributed scheduler (``"tcp://host:8786"``) or a client.
        ``None`` (default) runs on local processes. Workers must be able to import
        the tasks (``eelenv`` installed on them).
    workers : int, optional
        Local processes (default: all cores available to this process). ``1`` runs
        the lines one after the other in this process. Ignored with ``scheduler``.
    progress : bool
        Show a progress bar over lines (on a terminal, once the sweep has run for a
        second: :func:`eelenv.progress.progress`).
    retry_errors : bool
        Rerun lines journalled with status ``"error"`` (default). If False they are
        reported as failed again without running.
    desc : str, optional
        Label of the progress bar (default: the journal's file name).

    Returns
    -------
    SweepResult
        Records of all lines; ``failed`` lists the lines whose task raised.

    Raises
    ------
    ValueError
        Bad arguments, duplicate keys, ``out`` not a journal (a symbolic link, a folder,
        a file of something else), or the journal locked by another sweep.
    """
    if workers is not None:
        workers = check_int(workers, "workers", lo=1)
    _check_scheduler(scheduler)
    todo_lines = _check_lines(lines)
    path = Path(out)
    t0 = time.perf_counter()
    journal = Journal(path)
    try:
        old, bad, unverified = _read_records(path)
        _warn_skipped(path, bad, unverified, "; their lines rerun")
        records, reused, failed, todo = _reuse(todo_lines, old, retry_errors)
        computed: list[str] = []
        bar = None
        if progress:
            from .progress import progress as progress_bar  # terminal only, after 1 s

            bar = progress_bar(total=len(todo_lines), initial=len(records), unit="line",
                               desc=desc or path.name)
        try:
            if todo:
                with executor(scheduler, workers) as (ex, slots):
                    for rec in _stream(ex, todo, window=2 * slots):
                        journal.append(rec)
                        records[rec["key"]] = rec
                        computed.append(rec["key"])
                        if rec["status"] != "ok":
                            failed.append(rec["key"])
                        if bar is not None:
                            bar.update(1)
                            if failed:
                                bar.set_postfix(failed=len(failed))
        finally:
            if bar is not None:
                bar.close()
    finally:
        journal.close()
    ordered = {ln.key: records[ln.key] for ln in todo_lines}
    return SweepResult(records=ordered, computed=computed, reused=reused, failed=failed,
                       out=path, elapsed=time.perf_counter() - t0)


def _check_scheduler(scheduler: Any) -> None:
    """A scheduler is None, an address string or a ``distributed.Client``."""
    if scheduler is not None and not isinstance(scheduler, str):
        from distributed import Client

        if not isinstance(scheduler, Client):
            raise ValueError(f"scheduler must be an address string, a distributed.Client "
                             f"or None, got {type(scheduler).__name__}")


def _reuse(lines: list[Line], old: dict[str, dict[str, Any]], retry_errors: bool
           ) -> tuple[dict[str, dict[str, Any]], list[str], list[str], list[Line]]:
    """The journal's records that stand for ``lines`` (same key and fingerprint, "ok",
    or any status without ``retry_errors``): (records by key, reused keys, failed keys,
    the lines still to run)."""
    records: dict[str, dict[str, Any]] = {}
    reused, failed, todo = [], [], []
    for ln in lines:
        rec = old.get(ln.key)
        if rec is not None and rec.get("fingerprint") == ln.fingerprint and (
                rec.get("status") == "ok" or not retry_errors):
            records[ln.key] = rec
            (reused if rec.get("status") == "ok" else failed).append(ln.key)
        else:
            todo.append(ln)
    return records, reused, failed, todo


def _stream(ex: cf.Executor, todo: list[Line], *, window: int) -> Iterator[dict[str, Any]]:
    """Submit at most ``window`` lines at a time and yield records as they finish."""
    queue = iter(todo)
    running: dict[cf.Future, Line] = {}

    def fill() -> None:
        while len(running) < window:
            ln = next(queue, None)
            if ln is None:
                return
            running[ex.submit(_execute, ln)] = ln

    fill()
    while running:
        done, _ = cf.wait(running, return_when=cf.FIRST_COMPLETED)
        for fut in done:
            ln = running.pop(fut)
            try:
                rec = fut.result()
            except Exception as e:  # noqa: BLE001 - the worker process itself died
                rec = {"key": ln.key, "fingerprint": ln.fingerprint, "task": ln.task,
                       "params": ln.params, "status": "error", "elapsed": math.nan,
                       "error": f"worker lost: {type(e).__name__}: {e}",
                       "traceback": "".join(traceback.format_exception(e))}
            yield rec
        fill()
