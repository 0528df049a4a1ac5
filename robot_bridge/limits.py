"""Reach and joint limits of the arm, shared by the bridge (checks before sending) and the simulated arm.

The model is Cartesian: a 6-DOF arm standing at the origin of its base frame reaches a hollow cylinder
(``r_min <= sqrt(x^2 + y^2) <= r_max``, ``z_min <= z <= z_max``, in mm); the wrist turns within
``[rz_min, rz_max]`` degrees; speeds are bounded. A straight-line move (MOVEL) must also keep out of the
inner radius along the whole path, where the arm's own column stands.
"""

from __future__ import annotations

import contextlib
import math
from dataclasses import asdict, dataclass

from schemas.arm import ErrorCode

__all__ = ["ArmLimits", "LimitViolation"]


@dataclass(frozen=True)
class LimitViolation:
    """Why a target is refused: E_REACH (outside the reachable volume) or E_LIMIT (joint, speed)."""

    code: ErrorCode
    message: str


@dataclass(frozen=True)
class ArmLimits:
    """Limits of the arm (mm, degrees, mm/s, mm/s^2). The defaults are those of the simulated arm."""

    r_min: float = 150.0
    r_max: float = 750.0
    z_min: float = 0.0
    z_max: float = 600.0
    rz_min: float = -180.0
    rz_max: float = 180.0
    v_max: float = 1000.0
    a_max: float = 5000.0
    #: The slowest speed and acceleration a motion may ask for: below them a move would take longer than any
    #: real one (v=1e-300 would keep the arm "moving" for ever).
    v_min: float = 1.0
    a_min: float = 1.0

    def to_params(self) -> dict[str, str]:
        return {k.replace("_", ""): f"{v:g}" for k, v in asdict(self).items()}

    @classmethod
    def from_params(cls, params: dict[str, str], fallback: ArmLimits | None = None) -> ArmLimits:
        """Limits announced by an arm (HELLO's DONE), falling back to ``fallback`` for missing keys."""
        base = asdict(fallback or cls())
        for key in base:
            value = params.get(key.replace("_", ""))
            if value is not None:
                with contextlib.suppress(ValueError):
                    base[key] = float(value)
        return cls(**base)

    def intersect(self, other: ArmLimits) -> ArmLimits:
        """The stricter of two sets of limits."""
        return ArmLimits(
            r_min=max(self.r_min, other.r_min),
            r_max=min(self.r_max, other.r_max),
            z_min=max(self.z_min, other.z_min),
            z_max=min(self.z_max, other.z_max),
            rz_min=max(self.rz_min, other.rz_min),
            rz_max=min(self.rz_max, other.rz_max),
            v_max=min(self.v_max, other.v_max),
            a_max=min(self.a_max, other.a_max),
            v_min=max(self.v_min, other.v_min),
            a_min=max(self.a_min, other.a_min),
        )

    def check_point(self, x: float, y: float, z: float, rz: float) -> LimitViolation | None:
        r = math.hypot(x, y)
        if not self.r_min <= r <= self.r_max:
            return LimitViolation(
                ErrorCode.E_REACH,
                f"target ({x:.1f}, {y:.1f}) is {r:.1f} mm from the base, outside [{self.r_min:g}, {self.r_max:g}]",
            )
        if not self.z_min <= z <= self.z_max:
            return LimitViolation(ErrorCode.E_REACH, f"z={z:.1f} outside [{self.z_min:g}, {self.z_max:g}] mm")
        if not self.rz_min <= rz <= self.rz_max:
            return LimitViolation(ErrorCode.E_LIMIT, f"rz={rz:.1f} outside [{self.rz_min:g}, {self.rz_max:g}] deg")
        return None

    def check_speed(self, v: float | None, a: float | None) -> LimitViolation | None:
        if v is not None and not self.v_min <= v <= self.v_max:
            return LimitViolation(
                ErrorCode.E_LIMIT, f"speed v={v:g} outside [{self.v_min:g}, {self.v_max:g}] mm/s"
            )
        if a is not None and not self.a_min <= a <= self.a_max:
            return LimitViolation(
                ErrorCode.E_LIMIT, f"acceleration a={a:g} outside [{self.a_min:g}, {self.a_max:g}] mm/s^2"
            )
        return None

    def check_line(self, start: tuple[float, float], end: tuple[float, float]) -> LimitViolation | None:
        """A straight path in the xy plane must not pass within ``r_min`` of the base axis."""
        (x0, y0), (x1, y1) = start, end
        dx, dy = x1 - x0, y1 - y0
        length2 = dx * dx + dy * dy
        t = 0.0 if length2 == 0 else max(0.0, min(1.0, -(x0 * dx + y0 * dy) / length2))
        closest = math.hypot(x0 + t * dx, y0 + t * dy)
        if closest < self.r_min:
            return LimitViolation(
                ErrorCode.E_REACH, f"straight path passes {closest:.1f} mm from the base (min {self.r_min:g})"
            )
        return None
