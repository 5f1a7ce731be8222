"""A picture per rung of the task ladder: the expert at the start and the end of one
held-out episode, as the env's own ``render_mode="rgb_array"`` frames.

    python -m eelenv.figures.ladder [--out docs/figures/ladder.png] [--steps N]

Each rung of :data:`eelenv.tasks.LADDER` gets two frames side by side: the start of
the episode (seed ``DEFAULT_SEEDS[0]``) and its end (the horizon, or the step the
posture was lost at), under the rung's expert as the comparison builds it (the LQR
shape weight tuned on the training seeds, :func:`~eelenv.baselines.controllers.tuned_shape_weight`).
The frames show what each task is about: the base posture as a grey ghost, the flow
arrow, the target disc and the target on Reach, the forward branch to reach and the
seabed on Switch. The PNG is written atomically.
"""

from __future__ import annotations

import io
import sys
from pathlib import Path
from typing import Any

import numpy as np

from eelenv.validation import check_int

__all__ = ["ladder_figure"]


def _episode(rung: Any, steps: int | None, seed: int) -> tuple[np.ndarray, np.ndarray, str]:
    """(first frame, last frame, what happened) of one episode under the rung's expert."""
    from eelenv.baselines.compare import build_controller
    from eelenv.baselines.controllers import tuned_shape_weight
    from eelenv.baselines.rollout import play
    from eelenv.dynamics.task import build_task
    from eelenv.envs.garden_eel import GardenEelEnv
    from eelenv.tasks import scene_of

    scene = scene_of(rung.scene)
    w = tuned_shape_weight(build_task(scene))
    ctrl = build_controller(scene, "expert", {"lqr_shape_weight": w}, rung.scene)
    env = GardenEelEnv(scene=scene, render_mode="rgb_array")
    horizon = scene.horizon if steps is None else min(steps, scene.horizon)
    try:
        obs, _ = env.reset(seed=seed)
        first = env.render()
        what = f"held to step {horizon}"
        for s in play(ctrl, env, obs, steps=horizon):
            if s.terminated:
                what = f"lost at step {s.t}"
        last = env.render()
    finally:
        env.close()
    return first, last, what


def ladder_figure(out: str | Path = "docs/figures/ladder.png", *, steps: int | None = None,
                  seed: int | None = None) -> dict[str, Any]:
    """Write the figure; returns ``{"path", "rungs": {id: what happened}}``."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from eelenv.baselines.scoring import DEFAULT_SEEDS
    from eelenv.io import atomic_write_bytes
    from eelenv.tasks import LADDER

    steps = None if steps is None else check_int(steps, "steps", lo=1, exact=True)
    seed = DEFAULT_SEEDS[0] if seed is None else int(seed)
    runs = {r.id: (r, *_episode(r, steps, seed)) for r in LADDER}
    h, w = next(iter(runs.values()))[1].shape[:2]
    cols = 2  # rungs per row, each two frames
    rows = -(-len(runs) // cols)
    head = 60
    fig = Figure(figsize=(cols * 2 * w / 100, rows * (h + head) / 100), dpi=100)
    FigureCanvasAgg(fig)
    for i, (rid, (rung, first, last, what)) in enumerate(runs.items()):
        r, c = divmod(i, cols)
        y0 = 1 - (r + 1) * (h + head) / (rows * (h + head))
        for j, (img, label) in enumerate(((first, "start"), (last, what))):
            ax = fig.add_axes(((2 * c + j) / (2 * cols), y0, 1 / (2 * cols),
                               h / (rows * (h + head))))
            ax.set_axis_off()
            ax.imshow(img, interpolation="none")
            ax.set_title(label, fontsize=9)
        fig.text((2 * c + 1) / (2 * cols), y0 + (h + head - 24) / (rows * (h + head)),
                 f"{rid}: {rung.title} (expert, seed {seed})", ha="center", fontsize=11,
                 weight="bold")
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    path = Path(out)
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, buf.getvalue())
    return {"path": str(path), "rungs": {rid: v[3] for rid, v in runs.items()}}


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m eelenv.figures.ladder",
                                 description="A picture per rung of the task ladder.")
    ap.add_argument("--out", default="docs/figures/ladder.png")
    ap.add_argument("--steps", type=int, default=None,
                    help="steps per episode (default: each rung's horizon)")
    ap.add_argument("--seed", type=int, default=None)
    args = ap.parse_args(argv)
    rep = ladder_figure(args.out, steps=args.steps, seed=args.seed)
    print(f"wrote {rep['path']}")
    for rid, what in rep["rungs"].items():
        print(f"  {rid:22s} {what}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
