"""The robot bridge: carry out a build order on an arm, one confirmed command at a time.

:class:`Bridge` plans the order (:func:`robot_bridge.planner.plan_build`: nothing is sent unless the whole plan
is within the workspace and the arm's limits), then sends each command and waits for its ACK and DONE.

Recovery, and decisions the design leaves open:

- Connection lost: reconnect with exponential backoff (``reconnect_attempts`` tries), wait until the arm reports
  ``moving=0`` (it finishes the command it had), and resend the first unconfirmed command. Every command is an
  absolute pose or an absolute gripper state, so resending one that did complete is harmless; a part held when
  the link dropped is still held. If the arm cannot be reached again, the build stops with a report.
- ``ERR`` from the arm: the build stops at once with a report naming the step, command and code; E-stop (an
  ``ERR E_ESTOP`` or a ``* EVT ESTOP``) likewise, reported as ``aborted``. No RESET is sent on anyone's behalf.
- A grasp that takes nothing (``GRIP close`` answered ``held=none``) fails the build: the part is not where the
  order said.
- Timeout waiting for ACK or DONE: ABORT is sent and the build fails with E_TIMEOUT.
- :meth:`Bridge.abort` sends ABORT (the move under way stops where it is) and ends the build as ``aborted``.
- Dry run: the commands are printed, nothing is sent.
- Log: one JSON object per line for every line sent and received, every event and the final report.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import IO, Any, Literal

from robot_bridge.calibration import Calibration
from robot_bridge.client import ArmClient, ArmCommandError, ArmDisconnected, ArmError, ArmTimeout
from robot_bridge.limits import ArmLimits
from robot_bridge.planner import ArmCommand, BuildPlan, MotionSettings, PlanError, check_commands, plan_build
from schemas.arm import ErrorCode, Verb
from schemas.build import BuildEvent, BuildOrder, EventKind

__all__ = ["DEFAULT_ARM_PORT", "Bridge", "BridgeConfig", "BuildReport"]

#: Port of the simulated arm and the bridge's default arm port.
DEFAULT_ARM_PORT = 7460


@dataclass(frozen=True)
class BridgeConfig:
    """Where the arm is and how patient to be with it (seconds)."""

    arm_host: str = "127.0.0.1"
    arm_port: int = DEFAULT_ARM_PORT
    ack_timeout: float = 2.0
    done_timeout: float = 60.0
    idle_timeout: float = 5.0
    reconnect_attempts: int = 6
    backoff_initial: float = 0.1
    backoff_max: float = 2.0
    limits: ArmLimits = field(default_factory=ArmLimits)
    motion: MotionSettings = field(default_factory=MotionSettings)


@dataclass
class BuildReport:
    """How a build ended. ``status`` is done, aborted, failed or dry_run."""

    order_id: str
    cell: str
    status: Literal["done", "aborted", "failed", "dry_run"]
    steps_done: int
    of: int
    commands_confirmed: int
    commands_total: int
    message: str
    error_code: str | None = None
    failed_step: int | None = None
    failed_command: str | None = None
    reconnects: int = 0
    assignment: dict[int, int] = field(default_factory=dict)  # step -> index into the order's parts
    arm_unreachable: bool = False  # the arm could not be reached at all (``artgrid bridge`` exits 3)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


class _Stop(Exception):
    def __init__(
        self, status: Literal["aborted", "failed"], message: str, code: str | None = None, unreachable: bool = False
    ) -> None:
        super().__init__(message)
        self.status, self.message, self.code, self.unreachable = status, message, code, unreachable


class Bridge:
    """Carries out build orders on one arm.

    Parameters
    ----------
    config
        Arm address, timeouts, limits and motion settings.
    calibration
        Workspace -> robot mapping; the simulated arm's default if None.
    on_event
        Called with every :class:`schemas.BuildEvent` (the Zenoh link publishes them).
    log_path
        JSON-lines log of every command, reply, event and report (appended).
    out
        Where dry runs and progress lines are printed (None: silent).
    """

    def __init__(
        self,
        config: BridgeConfig | None = None,
        calibration: Calibration | None = None,
        *,
        on_event: Callable[[BuildEvent], None] | None = None,
        log_path: str | Path | None = None,
        out: Callable[[str], None] | None = None,
    ) -> None:
        self.config = config or BridgeConfig()
        self.calibration = calibration or Calibration.default()
        self.on_event = on_event
        self.out = out
        self._log: IO[str] | None = open(log_path, "a", encoding="utf-8") if log_path else None  # noqa: SIM115
        self._abort = asyncio.Event()
        self._estop_seen = False
        self._client: ArmClient | None = None
        self._order: BuildOrder | None = None
        self._step = 0

    def close(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    # -- logging and events
    def _write(self, record: dict[str, Any]) -> None:
        if self._log is not None:
            record = {"t": round(time.time(), 4), **record}
            self._log.write(json.dumps(record) + "\n")
            self._log.flush()

    def _on_line(self, direction: str, line: str) -> None:
        self._write({"kind": direction, "order_id": self._order.order_id if self._order else None, "line": line})

    def _emit(self, kind: EventKind, step: int | None = None, of: int | None = None, message: str = "") -> None:
        assert self._order is not None
        ev = BuildEvent(
            order_id=self._order.order_id, cell=self._order.cell, kind=kind, step=step, of=of, message=message[:1000]
        )
        self._write({"kind": "event", **ev.model_dump()})
        if self.out:
            where = f" step {step}/{of}" if step is not None else ""
            self.out(f"[{ev.order_id}] {kind}{where}{': ' + message if message else ''}")
        if self.on_event is not None:
            self.on_event(ev)

    def _on_notice(self, event: str) -> None:
        # latched: an e-stop that was reset before the next command still ends the build
        if event == "ESTOP":
            self._estop_seen = True

    # -- control
    def abort(self) -> None:
        """Stop the build under way: ABORT goes to the arm, the build ends as ``aborted``."""
        self._abort.set()
        client = self._client
        if client is not None and client.connected:
            task = asyncio.ensure_future(client.abort())
            task.add_done_callback(lambda t: t.exception())

    def plan(self, order: BuildOrder, limits: ArmLimits | None = None) -> BuildPlan:
        return plan_build(order, self.calibration, limits or self.config.limits, self.config.motion)

    async def execute(self, order: BuildOrder) -> BuildReport:
        """Plan and carry out ``order``; never raises for arm or order problems, it reports them."""
        self._order, self._abort, self._estop_seen = order, asyncio.Event(), False
        n_steps = len(order.assembly_sequence)
        self._emit("accepted", of=n_steps, message=f"{n_steps} steps, {len(order.parts)} loose parts")
        report = BuildReport(order.order_id, order.cell, "failed", 0, n_steps, 0, 0, "")
        try:
            plan = self.plan(order)
        except PlanError as exc:
            report.message = f"refused before moving: {exc}"
            report.error_code = "E_REACH" if "E_REACH" in str(exc) else ("E_LIMIT" if "E_LIMIT" in str(exc) else None)
            return self._finish(report, "failed")
        report.commands_total = len(plan.commands)
        report.assignment = {s.step: s.part_index for s in plan.steps}
        self._emit(
            "planned",
            of=n_steps,
            message=", ".join(f"step {s.step} <- part {s.part_index}" for s in plan.steps),
        )
        if order.dry_run:
            for c in plan.commands:
                line = f"step {c.step} {c.phase:<15} {c.text}"
                self._write({"kind": "dry_run", "order_id": order.order_id, "line": c.text, "step": c.step})
                if self.out:
                    self.out(line)
            report.message = f"dry run: {len(plan.commands)} commands, nothing sent"
            return self._finish(report, "dry_run")
        client = ArmClient(
            self.config.arm_host,
            self.config.arm_port,
            ack_timeout=self.config.ack_timeout,
            done_timeout=self.config.done_timeout,
            idle_timeout=self.config.idle_timeout,
            on_line=self._on_line,
            on_notice=self._on_notice,
        )
        self._client = client
        try:
            await self._run(plan, client, report)
            report.message = f"built {n_steps} steps"
            return self._finish(report, "done")
        except _Stop as stop:
            report.message, report.error_code, report.arm_unreachable = stop.message, stop.code, stop.unreachable
            return self._finish(report, stop.status)
        except asyncio.CancelledError:
            # the build's task was cancelled (Ctrl-C): the move under way must not run on unattended
            if client.connected:
                await client.abort()
            raise
        finally:
            self._client = None
            with contextlib.suppress(ArmError):
                await client.close()

    def _finish(self, report: BuildReport, status: Literal["done", "aborted", "failed", "dry_run"]) -> BuildReport:
        report.status = status
        kind: EventKind = "aborted" if status == "aborted" else "failed" if status == "failed" else "done"
        self._emit(kind, step=report.steps_done, of=report.of, message=report.message)
        self._write({"kind": "report", **report.to_dict()})
        return report

    async def _connect(self, client: ArmClient, first: bool) -> None:
        delay = self.config.backoff_initial
        attempts = 1 if first else self.config.reconnect_attempts
        for attempt in range(1, attempts + 1):
            if self._abort.is_set():
                raise _Stop("aborted", "aborted on request while reconnecting")
            try:
                await client.connect()
                return
            except ArmError as exc:
                last = str(exc)
            if attempt < attempts:
                await asyncio.sleep(delay)
                delay = min(delay * 2, self.config.backoff_max)
        where = "" if first else f" after {attempts} attempts"
        raise _Stop("failed", f"arm unreachable{where}: {last}", ErrorCode.E_TIMEOUT.value, unreachable=True)

    async def _settle(self, client: ArmClient) -> None:
        """After a reconnect: wait for the arm to finish what it was doing."""
        deadline = asyncio.get_running_loop().time() + self.config.done_timeout
        while True:
            status = (await client.request(Verb.STATUS)).params
            if status.get("estop") == "1":
                raise _Stop("aborted", "e-stop active on the arm after reconnecting", ErrorCode.E_ESTOP.value)
            if status.get("moving") != "1":
                return
            if asyncio.get_running_loop().time() > deadline:
                raise _Stop("failed", "arm still moving long after reconnecting", ErrorCode.E_TIMEOUT.value)
            await asyncio.sleep(0.05)

    async def _run(self, plan: BuildPlan, client: ArmClient, report: BuildReport) -> None:
        await self._connect(client, first=True)
        self._check_announced(client, plan.commands, "refused before moving")
        i, n = 0, len(plan.commands)
        of = report.of
        while i < n:
            cmd = plan.commands[i]
            if self._abort.is_set():
                await client.abort()
                raise _Stop("aborted", f"aborted on request before step {cmd.step} {cmd.phase}")
            if self._estop_seen:
                raise _Stop("aborted", f"e-stop before step {cmd.step} {cmd.phase}", ErrorCode.E_ESTOP.value)
            if cmd.step and i == plan.first_command_of(cmd.step):
                sp = next(s for s in plan.steps if s.step == cmd.step)
                self._emit(
                    "step_started",
                    step=cmd.step,
                    of=of,
                    message=f"type {sp.type} part {sp.part_index} at ({sp.part[0]:.1f}, {sp.part[1]:.1f}) -> "
                    f"({sp.target[0]:.1f}, {sp.target[1]:.1f}) rot {sp.target[2]:.1f}",
                )
            try:
                reply = await client.request(cmd.verb, cmd.params)
            except ArmDisconnected as exc:
                if self._abort.is_set():
                    raise _Stop("aborted", "aborted on request") from None
                report.reconnects += 1
                self._emit("reconnecting", step=cmd.step, of=of, message=f"{exc}; resuming at {cmd.phase}")
                try:
                    await self._connect(client, first=False)
                    await self._settle(client)
                except ArmError as again:
                    raise _Stop("failed", f"lost the arm again while resuming: {again}", "E_TIMEOUT") from None
                # the controller may have come back with other limits; the command before i gives the path start
                self._check_announced(client, plan.commands[max(i - 1, 0) :], "refused to resume")
                self._emit("resumed", step=cmd.step, of=of, message=f"resending {cmd.text}")
                continue
            except ArmCommandError as exc:
                self._fail_at(report, cmd)
                status: Literal["aborted", "failed"] = "aborted" if exc.code is ErrorCode.E_ESTOP else "failed"
                what = "e-stop" if status == "aborted" else "arm refused"
                raise _Stop(
                    status, f"{what} at step {cmd.step} {cmd.phase} ({cmd.text}): {exc}", exc.code.value
                ) from None
            except ArmTimeout as exc:
                self._fail_at(report, cmd)
                await client.abort()
                raise _Stop("failed", f"{exc} at step {cmd.step} {cmd.phase}; ABORT sent", exc.code.value) from None
            if reply.params.get("stopped") == "1" or self._abort.is_set():
                raise _Stop("aborted", f"aborted on request during step {cmd.step} {cmd.phase}")
            if cmd.phase == "pick.grip" and reply.params.get("held") == "none":
                self._fail_at(report, cmd)
                step = next(s for s in plan.steps if s.step == cmd.step)
                raise _Stop(
                    "failed",
                    f"step {cmd.step}: nothing grasped at part {step.part_index} "
                    f"(workspace {step.part[0]:g}, {step.part[1]:g})",
                )
            i += 1
            report.commands_confirmed = i
            if cmd.step and i - 1 == plan.last_command_of(cmd.step):
                report.steps_done = cmd.step
                self._emit("step_done", step=cmd.step, of=of)

    def _check_announced(self, client: ArmClient, commands: list[ArmCommand], what: str) -> None:
        announced = ArmLimits.from_params(client.hello, self.config.limits)
        problems = check_commands(commands, announced.intersect(self.config.limits))
        if problems:
            raise _Stop("failed", f"{what} (arm's announced limits): " + "; ".join(problems), "E_REACH")

    @staticmethod
    def _fail_at(report: BuildReport, cmd: ArmCommand) -> None:
        report.failed_step, report.failed_command = cmd.step, cmd.text
