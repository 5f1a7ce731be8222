"""An animated GIF of one episode under several controllers side by side.

``eelenv animate`` plays the same seeded episode of a named scene (by default the
unstable optimal reclining posture of ``GardenEel-v1``) under the passive eel,
the expert the comparison normalises on, and the shipped PPO policy. Every panel
is the env's own ``render_mode="rgb_array"`` frame (the eel, its base posture as
a grey ghost, the flow arrow); a panel whose posture is lost freezes on its last
frame and says when. The first ``slow`` steps are shown one by one (the passive
eel is lost within them), then every ``stride``-th step.

Controllers are picked by their labels in ``eelenv compare`` and built, tuned on
the training seeds, exactly as the comparison builds them; ``"learned (shipped)"``
is the policy in ``eelenv/data/<algo>_<scene>.zip``. The GIF is written atomically.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from eelenv.baselines.compare import LEARNED as SHIPPED
from eelenv.baselines.compare import SHIPPED_SUFFIX
from eelenv.validation import check_int

__all__ = ["EXPERT", "PANELS", "SHIPPED", "animate", "frame_steps"]

#: The controller the comparison normalises on (score 1): by its label in compare.
EXPERT = "expert"
#: SHIPPED: the label of the learned policy shipped for the scene, whatever its
#: algorithm ("learned (shipped)"; the panel is titled with the comparison's row
#: label, e.g. "ppo (shipped)").

#: The panels, left to right.
PANELS = ("passive", EXPERT, SHIPPED)


def frame_steps(steps: int, slow: int = 40, stride: int = 5) -> list[int]:
    """Steps drawn: 0, 1, …, ``slow``, then every ``stride``-th step, and the last one.

    >>> frame_steps(12, slow=3, stride=4)
    [0, 1, 2, 3, 7, 11, 12]
    """
    steps, slow, stride = (check_int(v, name, lo=low, exact=True) for name, v, low in
                           (("steps", steps, 1), ("slow", slow, 0), ("stride", stride, 1)))
    out = list(range(min(slow, steps) + 1))
    out += list(range(out[-1] + stride, steps + 1, stride))
    if out[-1] != steps:
        out.append(steps)
    return out


def _controllers(scene_name: str, labels: Sequence[str]) -> list[tuple[str, Any]]:
    """The labelled controllers, as ``eelenv compare`` builds and tunes them."""
    from eelenv.baselines.compare import comparison_controllers
    from eelenv.tasks import scene_of

    scene = scene_of(scene_name)  # unknown name: ValueError
    built: dict[str, Any] = {}
    if any(not label.endswith(SHIPPED_SUFFIX) for label in labels):
        built = comparison_controllers(scene)
    out = []
    for label in labels:
        if label.endswith(SHIPPED_SUFFIX):  # "learned (shipped)" or the row's label
            from eelenv.baselines.compare import build_controller, shipped_label

            title = shipped_label(scene_name)  # the panel is titled with its algorithm
            try:  # compare's own loading and label check
                out.append((title, build_controller(scene, label, {}, scene_name)))
            except RuntimeError as e:  # no policy ships for the scene
                raise ValueError(str(e)) from None
        elif label in built:
            out.append((label, built[label]))
        else:
            raise ValueError(f"unknown panel {label!r}; choose from "
                             f"{[*built, SHIPPED]}")
    return out


def _episode(ctrl: Any, scene: Any, seed: int, draw: list[int]
             ) -> tuple[list[np.ndarray], int | None, float]:
    """Frames at the steps in ``draw`` (stops when the posture is lost), the step it
    was lost at (None if held) and the episode's return (sum of rewards)."""
    from eelenv.baselines.rollout import play
    from eelenv.envs.garden_eel import GardenEelEnv

    env = GardenEelEnv(scene=scene, render_mode="rgb_array")
    try:
        obs, _ = env.reset(seed=seed)
        frames = [env.render()]
        wanted, lost, rewards = set(draw), None, []
        for s in play(ctrl, env, obs, steps=draw[-1]):
            rewards.append(s.reward)
            if s.terminated:
                lost = s.t
            if s.t in wanted or s.terminated:
                frames.append(env.render())
    finally:
        env.close()
    return frames, lost, float(np.sum(rewards))


def _panel_figure(ctrls: list[tuple[str, Any]], runs: dict[str, Any]
                  ) -> tuple[Any, list[Any], list[Any], Any]:
    """The figure: each panel's first frame under its label and status text, and a title."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    h, w = runs[ctrls[0][0]][0][0].shape[:2]
    n, head = len(ctrls), 70
    fig = Figure(figsize=(n * w / 100, (h + head) / 100), dpi=100)
    FigureCanvasAgg(fig)
    images, status = [], []
    for i, (label, _) in enumerate(ctrls):
        ax = fig.add_axes((i / n, 0.0, 1 / n, h / (h + head)))
        ax.set_axis_off()
        images.append(ax.imshow(runs[label][0][0], interpolation="none"))
        fig.text((i + 0.5) / n, (h + 22) / (h + head), label, ha="center", fontsize=13,
                 weight="bold")
        status.append(fig.text((i + 0.5) / n, (h + 5) / (h + head), "", ha="center",
                               fontsize=10))
    title = fig.text(0.5, (h + head - 20) / (h + head), "", ha="center", fontsize=11)
    return fig, images, status, title


def _pictures(ctrls: list[tuple[str, Any]], runs: dict[str, Any], draw: list[int], sc: Any,
              scene: str, seed: int, scale: float) -> list[Any]:
    """The GIF's pictures: the panels drawn at each step of ``draw``, scaled by ``scale``."""
    from PIL import Image

    fig, images, status, title = _panel_figure(ctrls, runs)
    posture = f"{sc.base} {sc.branch}" if sc.base == "optimal" else sc.base
    base = f"GardenEel-v1 {scene!r}: {posture} posture at Λ_D = {sc.drag:g}, seed {seed}"
    dt = sc.dt
    pictures = []
    for k, step in enumerate(draw):
        title.set_text(f"{base}:  t = {step * dt:.3f}  (step {step})")
        for i, (label, _) in enumerate(ctrls):
            frames, lost, _ = runs[label]
            images[i].set_data(frames[min(k, len(frames) - 1)])
            status[i].set_text(f"posture lost at t = {lost * dt:.3f}"
                               if lost is not None and step >= lost else
                               "held to the end" if step == draw[-1] else "holding")
        fig.canvas.draw()
        rgb = np.asarray(fig.canvas.buffer_rgba())[:, :, :3]
        im = Image.fromarray(np.ascontiguousarray(rgb))
        if scale != 1:
            im = im.resize((round(im.width * scale), round(im.height * scale)),
                           Image.Resampling.LANCZOS)
        pictures.append(im)
    return pictures


def animate(out: str | Path, *, scene: str = "default", panels: Sequence[str] = PANELS,
            seed: int | None = None, steps: int | None = None, slow: int = 40,
            stride: int = 5, fps: float = 20.0, scale: float = 0.75) -> dict[str, Any]:
    """Write the GIF; returns what it shows.

    Parameters
    ----------
    out : path
        The GIF (written atomically).
    scene : str
        A named scene of :mod:`eelenv.tasks`.
    panels : sequence of str
        Controller labels of ``eelenv compare`` (``"passive"``, ``"mpc"``, …) or
        ``"learned (shipped)"``, left to right.
    seed : int, optional
        Episode seed, the same for every panel (default: the comparison's first
        held-out seed).
    steps : int, optional
        Steps played (default: the scene's horizon).
    slow, stride : int
        See :func:`frame_steps`.
    fps : float
        Frames per second of the GIF.
    scale : float
        Size of the GIF relative to the env's frames side by side.

    Returns
    -------
    dict
        ``path``, ``frames``, ``size`` (width, height), ``bytes``, ``seed``, and per
        panel ``lost_at_step`` (None when held to the end) and ``return`` (the sum
        of the rewards over the steps played).
    """
    from PIL import Image

    from eelenv.baselines.scoring import DEFAULT_SEEDS
    from eelenv.io import atomic_write_bytes
    from eelenv.tasks import scene_of

    if not panels:
        raise ValueError("panels must name at least one controller")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be positive, got {fps!r}")
    if not (np.isfinite(scale) and 0 < scale <= 4):
        raise ValueError(f"scale must be in (0, 4], got {scale!r}")
    sc = scene_of(scene)
    seed = DEFAULT_SEEDS[0] if seed is None else int(seed)
    draw = frame_steps(sc.horizon if steps is None else steps, slow, stride)
    if draw[-1] > sc.horizon:
        raise ValueError(f"steps must be at most the scene's horizon {sc.horizon}, "
                         f"got {draw[-1]}")
    ctrls = _controllers(scene, list(panels))
    runs = {label: _episode(ctrl, sc, seed, draw) for label, ctrl in ctrls}

    pictures = _pictures(ctrls, runs, draw, sc, scene, seed, scale)
    # One palette for all frames (from the first), no dithering: flat colours compress.
    palette = pictures[0].quantize(colors=64, method=Image.Quantize.MEDIANCUT)
    gif = [p.quantize(palette=palette, dither=Image.Dither.NONE) for p in pictures]
    buf = io.BytesIO()
    gif[0].save(buf, format="GIF", save_all=True, append_images=gif[1:],
                duration=round(1000 / fps), loop=0, optimize=True)
    payload = buf.getvalue()
    atomic_write_bytes(out, payload)
    return {"path": str(out), "frames": len(gif), "size": list(gif[0].size),
            "bytes": len(payload), "seed": seed, "steps": draw[-1],
            "panels": {label: {"lost_at_step": runs[label][1],
                               "return": runs[label][2]} for label, _ in ctrls}}

