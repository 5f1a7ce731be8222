"""Physical units: the one place where metres and m/s become Λ_D and Λ_B (docs/model.md §1).

    Λ_D = l³ ρ C_D R v² / B_p,      Λ_B = l³ Δρ g π R² / B_p,   Δρ = ρ − ρ_eel.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .validation import check_finite

__all__ = ["Physical", "PHYSICAL"]


@dataclass(frozen=True, kw_only=True)
class Physical:
    """Physical constants of a garden eel in sea water (SI units).

    Defaults are docs/model.md §1's values; ``drag_coefficient`` may be 0.5 … 1.
    """

    water_density: float = 1028.0
    eel_density: float = 1000.0
    gravity: float = 9.81
    radius: float = 0.005
    stiffness: float = 1.5e-4
    drag_coefficient: float = 0.5

    def __post_init__(self) -> None:
        for name in ("water_density", "eel_density", "gravity", "radius", "stiffness",
                     "drag_coefficient"):
            v = check_finite(getattr(self, name), name, nonnegative=True)
            if name in ("radius", "stiffness", "water_density") and v == 0:
                raise ValueError(f"{name} must be positive, got {v!r}")

    def drag(self, length: float, speed: float) -> float:
        """Λ_D for exposed length ``length`` (m) in flow ``speed`` (m/s)."""
        length = check_finite(length, "length", nonnegative=True)
        speed = check_finite(speed, "speed", nonnegative=True)
        return (length**3 * self.water_density * self.drag_coefficient * self.radius
                * speed**2 / self.stiffness)

    def buoyancy(self, length: float) -> float:
        """Λ_B for exposed length ``length`` (m); positive when lighter than water."""
        length = check_finite(length, "length", nonnegative=True)
        return (length**3 * (self.water_density - self.eel_density) * self.gravity
                * math.pi * self.radius**2 / self.stiffness)

    def drag_per_length_cubed(self, speed: float) -> float:
        """Λ_D / l³ (1/m³) at ``speed``: Λ_D = this · l³."""
        return self.drag(1.0, speed)

    def length_for_drag(self, drag: float, speed: float) -> float:
        """Exposed length (m) at which the flow ``speed`` gives Λ_D = ``drag``."""
        drag = check_finite(drag, "drag", nonnegative=True)
        c = self.drag_per_length_cubed(speed)
        if c == 0:
            return math.inf if drag > 0 else 0.0
        return (drag / c) ** (1.0 / 3.0)

    def speed_for_drag(self, drag: float, length: float) -> float:
        """Flow speed (m/s) giving Λ_D = ``drag`` at exposed length ``length``."""
        drag = check_finite(drag, "drag", nonnegative=True)
        c = self.drag(length, 1.0)
        if c == 0:
            raise ValueError("length must be positive to convert a drag to a speed")
        return math.sqrt(drag / c)


#: docs/model.md §1 values.
PHYSICAL = Physical()
