"""Where work runs: a local process pool whose workers die with their parent, this
process alone (``workers=1``), or a Dask cluster, behind one context manager
(:func:`executor`). The sweeps, the comparison, the ladder runs and tuning all run
their jobs through it.

A pool worker exits when the process that started it dies, even by ``kill -9``
(:func:`die_with_parent`): nothing is left running.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing
import os
import select
import signal
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

__all__ = ["cpu_count", "die_with_parent", "executor"]


class _SerialExecutor(cf.Executor):
    """Runs each submission at once in this process (``workers=1``; easy to debug)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> cf.Future:
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as e:  # noqa: BLE001 - handed to the caller via the future
            fut.set_exception(e)
        return fut


def cpu_count() -> int:
    """The cores this process may run on (its CPU affinity where there is one)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def executor(scheduler: Any, workers: int | None) -> Iterator[tuple[cf.Executor, int]]:
    """Yield (executor, slots): the local pool or a Dask client's executor."""
    if scheduler is None:
        n = cpu_count() if workers is None else workers
        if n == 1:
            yield _SerialExecutor(), 1
            return
        ctx = multiprocessing.get_context(_start_method())
        ex = cf.ProcessPoolExecutor(max_workers=n, mp_context=ctx, initializer=die_with_parent,
                                    initargs=(os.getpid(),))
        try:
            yield ex, n
        except BaseException:
            _abort_pool(ex)
            raise
        else:
            ex.shutdown(wait=True)
        return
    from distributed import Client

    own = not isinstance(scheduler, Client)
    client = Client(scheduler) if own else scheduler
    try:
        slots = max(1, sum(client.nthreads().values()))
        # pure=False: a rerun really reruns instead of returning Dask's cached result.
        yield client.get_executor(pure=False), slots
    finally:
        if own:
            client.close()


def _start_method() -> str:
    """forkserver where it exists (fork would copy the locks of the parent's threads:
    tqdm, Dask); fork when ``__main__`` cannot be re-imported by a fresh process
    (code piped to ``python -``), since forkserver and spawn would fail there."""
    import sys

    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    spec = getattr(main, "__spec__", None)
    methods = multiprocessing.get_all_start_methods()
    if spec is None and path is not None and not os.path.exists(path) and "fork" in methods:
        return "fork"
    return "forkserver" if "forkserver" in methods else "spawn"


def die_with_parent(parent: int) -> None:
    """Make a pool worker exit when the sweep process ``parent`` dies.

    A pool worker blocks on its call queue, whose write end it holds itself, so the
    parent's death (``kill -9``: no cleanup runs) never reaches it and it would run
    on under PID 1. Two guards: on Linux the kernel kills the worker when its own
    parent (the forkserver, which exits when the sweep process does) dies
    (``PR_SET_PDEATHSIG``), and a daemon thread waits on the sweep process itself
    (a pidfd where there is one, else a poll every 0.5 s) and ends the worker.
    """
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG = 1
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass
    threading.Thread(target=_exit_with, args=(parent,), name="eelenv-parent-watch",
                     daemon=True).start()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # pragma: no cover - exists, owned by someone else
        return True
    return True


def _exit_with(parent: int) -> None:
    """Block until process ``parent`` has exited, then end this process at once."""
    fd = None
    with contextlib.suppress(AttributeError, OSError):
        fd = os.pidfd_open(parent)  # readable once the process has exited
    if fd is not None:
        select.select([fd], [], [])
    else:  # pragma: no cover - no pidfd (old kernel, not Linux)
        while _alive(parent):
            time.sleep(0.5)
    os._exit(70)  # the sweep is gone: nobody reads this worker's result


def _abort_pool(ex: cf.ProcessPoolExecutor) -> None:
    """Cancel queued lines and stop this pool's workers (interrupted sweep)."""
    procs = list(getattr(ex, "_processes", {}).values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:  # only the processes this pool started, by handle
        with contextlib.suppress(Exception):
            p.terminate()
