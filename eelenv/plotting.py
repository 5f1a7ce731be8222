"""Plotting set-up (matplotlib, imported lazily, Agg) and atomic saving of a figure
with its data: used by the figures, the benchmarks and the comparison."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from .io import atomic_write_bytes

__all__ = ["plt", "save"]


def plt():  # noqa: ANN201 - matplotlib is optional and imported lazily
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as pyplot

    pyplot.rcParams.update({"figure.dpi": 110, "font.size": 9, "axes.grid": True,
                            "grid.alpha": 0.3})
    return pyplot


def _jsonable(x: Any) -> Any:
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.floating, np.integer, np.bool_)):
        return x.item()
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def save(fig: Any, data: dict, stem: Path) -> Path:
    """Write ``stem.png`` and ``stem.json`` atomically; returns the PNG path."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", bbox_inches="tight")
    plt().close(fig)
    png = stem.with_suffix(".png")
    atomic_write_bytes(png, buf.getvalue())
    atomic_write_bytes(stem.with_suffix(".json"),
                       json.dumps(_jsonable(data), indent=1).encode())
    return png
