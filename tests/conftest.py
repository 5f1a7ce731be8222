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
