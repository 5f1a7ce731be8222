"""The crossing test's two box filters (a few rows, a batch) find the same crossings."""

from __future__ import annotations

import math

import numpy as np

from eelenv.dynamics import task as task_module
from eelenv.dynamics.task import build_task
from eelenv.tasks import scene_of


def test_single_rows_and_a_batch_give_the_same_crossings():
    """Wiggly shapes (as in tests/envs/test_switch_env.py, which checks the batch against
    a brute-force segment check): each row alone takes the few-rows filter, the whole
    set the batch filter; both must name the same crossing rows, both kinds present."""
    t = build_task(scene_of("switch"))
    Qs, q0 = t._position_rows
    rng = np.random.default_rng(7)
    s = t.sigma[1:]
    th = np.array([math.pi / 2 + sum(rng.normal() * rng.uniform(0.2, 2.5)
                                     * np.sin((m + 0.5) * math.pi * s) for m in range(6))
                   for _ in range(200)])
    ys = np.sin(th) @ Qs.T + q0
    assert len(th) >= task_module._BOX_SPLIT
    batch = t._crosses(th, ys)
    alone = np.array([t._crosses(th[i:i + 1], ys[i:i + 1])[0] for i in range(len(th))])
    assert 20 < batch.sum() < 180  # 161 of 200 cross
    np.testing.assert_array_equal(alone, batch)
