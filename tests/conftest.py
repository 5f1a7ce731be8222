import os

# Keep BLAS single-threaded in tests: the machine has 2 cores and tests may run in
# parallel with other work; results must not depend on threading.
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")


import pytest  # noqa: E402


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
