"""From a build order to arm commands: assign parts to steps, map to robot millimetres, expand, check.

Nothing here talks to an arm; :func:`plan_build` either returns a complete, checked list of commands or raises
:class:`PlanError` naming every problem, so a build that cannot finish never starts.

Decisions the design leaves open:

- An order planned by the service carries ``plan``: the part and target pose of every step. The bridge takes it
  as given (it only checks that each part is of its step's type) and plans the motion.
- Otherwise (an order written by hand) targets are the steps' observation-frame poses (``x_obs``, ``y_obs``), or
  with ``origin`` the registered poses shifted by ``origin - (100, 100)``. The registration is a translation, so
  the rotation is the step's.
- Parts are matched to steps per type by :func:`scipy.optimize.linear_sum_assignment` on the workspace distance
  between part and target (total travel with the part in the gripper is minimal). Extra parts stay where they are.
- Every step expands to eight commands: ``MOVEJ`` above the part, ``MOVEL`` down to its grasp height,
  ``GRIP close``, ``MOVEL`` up; then the same over the target with ``GRIP open``. The build starts with
  ``GRIP open`` and ends with ``HOME``.
- Wrist: among the rotations that grip the part the same way (its rz plus multiples of its symmetry, within the
  wrist limits) the planner takes the one nearest the wrist's current angle, and likewise at the target, so
  the wrist turns as little as possible. A disc is never turned.
- Every part and target must lie within the calibration's workspace bounds, and every command within the arm's
  limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import linear_sum_assignment

from robot_bridge.calibration import Calibration, CalibrationError
from robot_bridge.limits import ArmLimits
from robot_bridge.parts import PART_TYPES, part_type
from robot_bridge.protocol import format_number
from schemas.arm import MOTION_VERBS, Verb
from schemas.build import BuildOrder

__all__ = ["ArmCommand", "BuildPlan", "MotionSettings", "PlanError", "StepPlan", "plan_build", "resolve_type"]

GRID_CENTRE = 100.0
_NAMES = {t.name: t.id for t in PART_TYPES.values()}


class PlanError(ValueError):
    """A build order that cannot be carried out; ``problems`` lists every reason."""

    def __init__(self, problems: list[str]) -> None:
        super().__init__("; ".join(problems))
        self.problems = problems


@dataclass(frozen=True)
class MotionSettings:
    """Heights (mm above the grasp point) and speeds (mm/s) of the expanded moves."""

    approach_height: float = 100.0
    travel_speed: float = 500.0
    fine_speed: float = 150.0


@dataclass(frozen=True)
class ArmCommand:
    """One command of a plan; ``step`` 0 is the preamble/postamble."""

    step: int
    phase: str
    verb: Verb
    params: dict[str, str] = field(default_factory=dict)

    @property
    def text(self) -> str:
        return self.verb.value + "".join(f" {k}={v}" for k, v in self.params.items())


@dataclass(frozen=True)
class StepPlan:
    """Which part goes where in one step (workspace units and robot mm/deg)."""

    step: int
    type: int
    part_index: int
    part: tuple[float, float, float]  # u, v, rotation of the loose part
    target: tuple[float, float, float]  # u, v, rotation where it goes
    pick: tuple[float, float, float, float]  # x, y, z, rz of the TCP at the grasp
    place: tuple[float, float, float, float]


@dataclass(frozen=True)
class BuildPlan:
    steps: list[StepPlan]
    commands: list[ArmCommand]

    def first_command_of(self, step: int) -> int:
        return next(i for i, c in enumerate(self.commands) if c.step == step)

    def last_command_of(self, step: int) -> int:
        return max(i for i, c in enumerate(self.commands) if c.step == step)


def resolve_type(ref: int | str) -> int:
    """A type reference (id or catalog name) as an id."""
    if isinstance(ref, int):
        return ref
    if ref in _NAMES:
        return _NAMES[ref]
    raise PlanError([f"unknown part type {ref!r} (known: {', '.join(sorted(_NAMES))})"])


def _nearest(base: float, period: float, near: float, lo: float, hi: float) -> float | None:
    """The angle ``base + k * period`` within ``[lo, hi]`` closest to ``near`` (``period`` 0: any angle)."""
    if period <= 0:
        return min(max(near, lo), hi)
    k0 = math.ceil((lo - base) / period)
    options = [base + k * period for k in range(k0, k0 + int((hi - lo) // period) + 2)]
    options = [a for a in options if lo - 1e-9 <= a <= hi + 1e-9]
    return min(options, key=lambda a: abs(a - near)) if options else None


def _targets(order: BuildOrder) -> list[tuple[float, float, float]]:
    if order.plan is not None:
        return [(p.x, p.y, p.rotation) for p in order.plan]
    if order.origin is None:
        return [(s.x_obs, s.y_obs, s.rotation) for s in order.assembly_sequence]
    dx, dy = order.origin[0] - GRID_CENTRE, order.origin[1] - GRID_CENTRE
    return [(s.x + dx, s.y + dy, s.rotation) for s in order.assembly_sequence]


def _assign(order: BuildOrder, part_types: list[int], targets: list[tuple[float, float, float]]) -> list[int]:
    """Part index for each step: the service's plan, or an optimal assignment per type."""
    if order.plan is not None:
        wrong = [
            f"step {s.step} needs a {part_type(s.type).name} (type {s.type}) but its planned part {p.part} is type "
            f"{part_types[p.part]}"
            for s, p in zip(order.assembly_sequence, order.plan, strict=True)
            if part_types[p.part] != s.type
        ]
        if wrong:
            raise PlanError(wrong)
        return [p.part for p in order.plan]
    chosen = [-1] * len(targets)
    problems = []
    for t in sorted({s.type for s in order.assembly_sequence}):
        steps = [i for i, s in enumerate(order.assembly_sequence) if s.type == t]
        parts = [j for j, pt in enumerate(part_types) if pt == t]
        if len(parts) < len(steps):
            problems.append(
                f"{len(steps)} step(s) need a {part_type(t).name} (type {t}) but only {len(parts)} loose one(s) given"
            )
            continue
        cost = np.array(
            [
                [math.hypot(order.parts[j].x - targets[i][0], order.parts[j].y - targets[i][1]) for j in parts]
                for i in steps
            ]
        )
        rows, cols = linear_sum_assignment(cost)
        for r, c in zip(rows, cols, strict=True):
            chosen[steps[r]] = parts[c]
    if problems:
        raise PlanError(problems)
    return chosen


def plan_build(
    order: BuildOrder,
    calibration: Calibration | None = None,
    limits: ArmLimits | None = None,
    motion: MotionSettings | None = None,
    *,
    wrist_start: float = 0.0,
) -> BuildPlan:
    """Plan ``order``: every command it will send, all checked. Raises PlanError listing every problem."""
    cal = calibration or Calibration.default()
    lim = limits or ArmLimits()
    mot = motion or MotionSettings()
    part_types = [resolve_type(loose.type) for loose in order.parts]
    targets = _targets(order)
    problems: list[str] = []
    for j, loose in enumerate(order.parts):
        if not cal.in_bounds(loose.x, loose.y):
            problems.append(f"part {j} at ({loose.x:g}, {loose.y:g}) lies outside the workspace bounds {cal.bounds}")
    for s, (u, v, _) in zip(order.assembly_sequence, targets, strict=True):
        if not cal.in_bounds(u, v):
            problems.append(f"step {s.step} target ({u:.1f}, {v:.1f}) lies outside the workspace bounds {cal.bounds}")
    if problems:
        raise PlanError(problems)
    assignment = _assign(order, part_types, targets)

    steps: list[StepPlan] = []
    commands = [ArmCommand(0, "prepare", Verb.GRIP, {"state": "open"})]
    wrist = wrist_start
    for s, (tu, tv, trot), j in zip(order.assembly_sequence, targets, assignment, strict=True):
        p = order.parts[j]
        kind = part_type(s.type)
        z = cal.table_z + kind.grasp_z
        try:
            px, py = cal.to_robot(p.x, p.y)
            qx, qy = cal.to_robot(tu, tv)
            part_rz = cal.rz_to_robot(p.x, p.y, p.rotation)
            target_rz = cal.rz_to_robot(tu, tv, trot)
        except CalibrationError as exc:
            problems.append(f"step {s.step}: {exc}")
            continue
        pick_rz = _nearest(part_rz, kind.symmetry, wrist, lim.rz_min, lim.rz_max)
        place_rz = _nearest(target_rz, kind.symmetry, pick_rz if pick_rz is not None else wrist, lim.rz_min, lim.rz_max)
        if pick_rz is None or place_rz is None:
            problems.append(f"step {s.step}: no wrist angle within [{lim.rz_min:g}, {lim.rz_max:g}] fits the part")
            continue
        wrist = place_rz
        steps.append(
            StepPlan(
                s.step, s.type, j, (p.x, p.y, p.rotation), (tu, tv, trot), (px, py, z, pick_rz), (qx, qy, z, place_rz)
            )
        )
        up = z + mot.approach_height
        for side, (x, y, rz), grip in (("pick", (px, py, pick_rz), "close"), ("place", (qx, qy, place_rz), "open")):

            def pose(zz: float, v: float, x: float = x, y: float = y, rz: float = rz) -> dict[str, str]:
                return {
                    "x": format_number(x),
                    "y": format_number(y),
                    "z": format_number(zz),
                    "rz": format_number(rz),
                    "v": format_number(v),
                }

            commands += [
                ArmCommand(s.step, f"{side}.approach", Verb.MOVEJ, pose(up, mot.travel_speed)),
                ArmCommand(s.step, f"{side}.descend", Verb.MOVEL, pose(z, mot.fine_speed)),
                ArmCommand(s.step, f"{side}.grip", Verb.GRIP, {"state": grip}),
                ArmCommand(s.step, f"{side}.retract", Verb.MOVEL, pose(up, mot.fine_speed)),
            ]
    commands.append(ArmCommand(0, "finish", Verb.HOME, {"v": format_number(mot.travel_speed)}))
    problems += check_commands(commands, lim)
    if problems:
        raise PlanError(problems)
    return BuildPlan(steps, commands)


def check_commands(commands: list[ArmCommand], limits: ArmLimits) -> list[str]:
    """Every reach, wrist and speed problem of a command list, as messages naming step and phase."""
    problems = []
    last: tuple[float, float] | None = None
    for c in commands:
        p = c.params
        v = float(p["v"]) if "v" in p else None
        bad = limits.check_speed(v, None)
        if c.verb in MOTION_VERBS:
            x, y, z, rz = (float(p[k]) for k in ("x", "y", "z", "rz"))
            bad = bad or limits.check_point(x, y, z, rz)
            if bad is None and c.verb is Verb.MOVEL and last is not None:
                bad = limits.check_line(last, (x, y))
            last = (x, y)
        if bad is not None:
            problems.append(f"step {c.step} {c.phase} ({c.text}): {bad.code.value} {bad.message}")
    return problems
