"""Drawing of the eel: the centreline, the base posture as a ghost and the flow.

Matplotlib is imported here only, when a render mode is set.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..dynamics.task import TaskDynamics
from ..posture import spectral

#: Whether the "human mode without a display" warning was given (once a process).
_warned_headless = False


def has_display(backend: str) -> bool:
    """Whether matplotlib ``backend`` shows windows (it is not one of the file/buffer ones).

    Without a display (no ``DISPLAY`` on Linux, or ``MPLBACKEND=agg``) matplotlib
    falls back to a non-interactive backend such as Agg.
    """
    try:
        from matplotlib.backends import BackendFilter, backend_registry
    except ImportError:  # matplotlib < 3.9
        from matplotlib import rcsetup

        headless = [b.lower() for b in rcsetup.non_interactive_bk]
    else:
        headless = backend_registry.list_builtin(BackendFilter.NON_INTERACTIVE)
    return backend.lower() not in headless


def _warn_headless(backend: str) -> None:
    global _warned_headless
    if not _warned_headless:
        _warned_headless = True
        import gymnasium as gym

        gym.logger.warn(f"render_mode='human' but matplotlib has no display (backend "
                        f"{backend!r}): nothing is shown. Use render_mode='rgb_array' "
                        "for frames, or set a GUI backend (MPLBACKEND) with a display.")


class Renderer:
    """Draws frames for ``render_mode`` "rgb_array" (an (H, W, 3) uint8 array) or "human".

    In "human" mode without a display nothing is drawn (there is nobody to see it)
    and a warning says so, once per process.
    """

    def __init__(self, task: TaskDynamics, mode: str, size: tuple[int, int] = (480, 280)) -> None:
        self.display = True
        if mode == "human":
            import matplotlib.pyplot as plt

            self.display = has_display(plt.get_backend())
            if not self.display:
                _warn_headless(plt.get_backend())
        if mode == "rgb_array" or not self.display:
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self.fig = Figure(figsize=(size[0] / 100, size[1] / 100), dpi=100)
            FigureCanvasAgg(self.fig)
        else:
            plt.ion()
            self.fig = plt.figure(figsize=(size[0] / 100, size[1] / 100), dpi=100)
        self.mode = mode
        self.task = task
        n = task.n
        self.Q = spectral.integration_matrix(n)
        self.fine = np.linspace(0.0, 1.0, 101)
        self.E = spectral.interpolation_matrix(n, self.fine)
        # The view fits any posture (upright to flat on the seabed) in a 2.1 × 1.2
        # box; the figure's aspect is close to it, so the axes fill the frame.
        self.ax = self.fig.add_axes((0.01, 0.01, 0.98, 0.98))
        bx, by = self._centreline(task.theta0)
        switch = task.scene.termination == "admissible"
        self.ax.plot(bx, by, color="0.75", lw=6, solid_capstyle="round",
                     label="reclining branch (start)" if switch else "base posture")
        if switch:  # the Switch rung: the branch to reach, and the seabed that ends it
            from ..scene import base_posture

            other = "forward" if task.scene.branch == "reclining" else "reclining"
            n = task.n
            th = base_posture(task.scene.replace(branch=other)).resample(n)[0]
            fx, fy = self._centreline(th)
            self.ax.plot(fx, fy, color="tab:green", lw=3, ls="--",
                         label=f"{other} branch (target)")
            self.ax.axhspan(-0.1, 0.0, color="tab:olive", alpha=0.3, lw=0)
        (self.line,) = self.ax.plot(bx, by, color="tab:brown", lw=4, solid_capstyle="round",
                                    label="eel")
        self.ax.axhline(0.0, color="k", lw=1)
        self.ax.set_xlim(-1.05, 1.05)
        self.ax.set_ylim(-0.1, 1.1)
        self.ax.set_aspect("equal")
        self.ax.set_xticks([])
        self.ax.set_yticks([])
        self.arrow: Any = None
        # The reach rung: the target disc and the episode's head target.
        self.target_mark: Any = None
        if task.reach_center is not None:
            from matplotlib.patches import Circle

            self.ax.add_patch(Circle(tuple(task.reach_center), task.scene.reach_radius,
                                     fill=False, ls="--", color="tab:green", lw=1))
            (self.target_mark,) = self.ax.plot([], [], "*", ms=14, color="tab:red",
                                               label="head target")
        self.text = self.ax.text(-1.0, 1.0, "", fontsize=10, va="top")
        self.ax.legend(loc="upper right", fontsize=9)

    def _centreline(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th = self.E @ theta
        x = np.concatenate([[0.0], np.cumsum(0.5 * (np.cos(th[1:]) + np.cos(th[:-1])))]) * 0.01
        y = np.concatenate([[0.0], np.cumsum(0.5 * (np.sin(th[1:]) + np.sin(th[:-1])))]) * 0.01
        return x, y

    def draw(self, dtheta: np.ndarray, flow: float,
             target: np.ndarray | None = None) -> np.ndarray | None:
        """A frame of the shape δθ in the flow v/v₀ (with the head target, if any)."""
        if not self.display:
            return None
        if self.target_mark is not None and target is not None:
            self.target_mark.set_data([target[0]], [target[1]])
        theta = self.task.theta0.copy()
        theta[1:] += dtheta
        x, y = self._centreline(theta)
        self.line.set_data(x, y)
        if self.arrow is not None:
            self.arrow.remove()
        length = 0.4 * max(flow, 0.0)
        self.arrow = self.ax.arrow(-0.95, 0.82, length, 0.0, width=0.015, color="tab:blue")
        self.text.set_text(f"flow v/v0 = {flow:.3f}")
        self.fig.canvas.draw()
        if self.mode == "rgb_array":
            buf = np.asarray(self.fig.canvas.buffer_rgba())
            return np.array(buf[:, :, :3])
        import matplotlib.pyplot as plt

        plt.pause(0.001)
        return None

    def close(self) -> None:
        if self.mode == "human" and self.display:
            import matplotlib.pyplot as plt

            plt.close(self.fig)
