import os

# Keep BLAS single-threaded in tests: the machine has 2 cores and tests may run in
# parallel with other work; results must not depend on threading.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")


import pytest  # noqa: E402


def pytest_configure(config):
    """The suite's own disk cache: a fresh temporary folder per run (removed after it),
    so the tests neither read what a user's ``~/.cache/eelenv`` holds nor leave files
    there, and every run starts cold as on a clean machine (the default suite takes
    about as long either way: the bulky artefacts ship in ``eelenv/data``).
    ``EELENV_TEST_CACHE`` names a folder to use instead (kept between runs)."""
    import shutil
    import tempfile

    kept = os.environ.get("EELENV_TEST_CACHE")
    if kept:
        os.environ["EELENV_CACHE"] = kept
        return
    folder = tempfile.mkdtemp(prefix="eelenv-test-cache-")
    os.environ["EELENV_CACHE"] = folder
    config.add_cleanup(lambda: shutil.rmtree(folder, ignore_errors=True))


@pytest.fixture(scope="session")
def named_scene():
    """``named_scene("default")``: a named task of :mod:`eelenv.tasks` (with overrides)."""
    from eelenv.tasks import scene_of

    return scene_of


@pytest.fixture(scope="session")
def task_of():
    """``task_of(scene)``: its :class:`~eelenv.dynamics.task.TaskDynamics`, built once
    per scene in the session (scenes are frozen and hashable)."""
    from eelenv.dynamics.task import build_task

    cache = {}

    def get(scene):
        if scene not in cache:
            cache[scene] = build_task(scene)
        return cache[scene]

    return get


def _damaged(data: bytes, seed: int = 0) -> dict[str, bytes]:
    """The four damages of a file: truncated, empty, random, 64 flipped bytes."""
    import random

    rng = random.Random(seed)
    flipped = bytearray(data)
    for i in rng.sample(range(len(data)), 64):
        flipped[i] ^= 0xFF
    return {"truncated": data[:len(data) // 2], "empty": b"",
            "random": rng.randbytes(len(data)), "64 flipped bytes": bytes(flipped)}


@pytest.fixture(scope="session")
def damaged():
    """``damaged(data, seed=0)``: the four damages of a file's bytes, by name
    (truncated, empty, random, 64 flipped bytes)."""
    return _damaged
