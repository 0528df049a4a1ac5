"""A simulated arm controller: a Cartesian 6-DOF arm over a table, served on a TCP socket.

:class:`SimArm` is the model (pose, gripper, parts on the table, simulated time); :class:`SimArmServer` serves it
over the arm link by wrapping one :class:`robot_bridge.protocol.Connection` per client.

Model and decisions:

- The tool centre point (TCP) has a pose ``x, y, z, rz`` in the robot base frame (mm, degrees). Targets are
  checked against :class:`robot_bridge.limits.ArmLimits` (``E_REACH``/``E_LIMIT``) before anything moves.
- A move takes ``max(distance / v, |turn| / wrist_speed)`` simulated seconds (acceleration is validated, not
  modelled); ``time_scale`` simulated seconds pass per real second, so tests run fast. Poses are interpolated
  linearly, MOVEJ included (its path is not modelled; only MOVEL checks the straight path against the column).
- One motion at a time: a move or GRIP while moving is ``E_BUSY``. ``ABORT`` stops the motion where it is; the
  stopped move answers ``DONE stopped=1`` with the pose it reached. ``STATUS``, ``PING`` and ``ABORT`` are served
  at any time.
- Closing the gripper picks the nearest part whose grasp point (half its height above the table) is within
  ``tol_xy`` mm, ``tol_z`` mm and ``tol_rz`` degrees (modulo the part's symmetry) of the TCP: ``DONE held=<id>``
  (or ``held=none``). Opening it drops the part on the table at the TCP's x, y and rz (plus the part's turn
  relative to the gripper when it was taken): ``DONE released=<id>``.
- A dropped connection does not stop the arm: a move under way completes and a held part stays in the gripper,
  as on a controller whose motion program outlives its socket.
- E-stop (:meth:`SimArm.trigger_estop`, or a fault) stops the motion, answers it ``ERR E_ESTOP``, broadcasts
  ``* EVT ESTOP`` and refuses motion until ``RESET`` (which broadcasts ``* EVT READY``).
- Fault injection (:class:`Faults`) counts *action* commands (the verb table's ``action`` trait, see
  :data:`schemas.arm.VERBS`: HOME, MOVEJ, MOVEL, GRIP) from 1 since start.
- Each verb has a handler (:attr:`SimArmServer.handlers`); a verb without one is answered ``ERR E_UNKNOWN``.
- The world (parts and TCP) is readable in process (:meth:`SimArm.world`) and, with ``world_path``, as a JSON
  file rewritten atomically (temp file, fsync, rename) on every change.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import random
from collections.abc import Awaitable, Callable, Iterable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

from robot_bridge.limits import ArmLimits
from robot_bridge.parts import PART_TYPES, angle_diff, part_type, symmetric_rotation_error
from robot_bridge.protocol import (
    BadRequest,
    Connection,
    LocalProtocolError,
    Notice,
    RemoteProtocolError,
    Reply,
    Request,
    RequestReceived,
    Role,
    format_number,
)
from schemas.arm import VERBS, ErrorCode, Verb
from schemas.files import write_atomically

__all__ = ["ArmFault", "Faults", "Pose", "SimArm", "SimArmServer", "SimPart", "load_parts"]

#: Serves one request: answers it through the callback (ACK, DONE) or raises ArmFault (ERR).
Handler = Callable[[Request, Callable[[Reply], None], asyncio.StreamWriter], Awaitable[None]]


class ArmFault(Exception):
    """A command the arm refuses or cannot finish; becomes ``ERR <code> <text>``."""

    def __init__(self, code: ErrorCode, text: str) -> None:
        super().__init__(f"{code.value} {text}")
        self.code = code
        self.text = text


@dataclass(frozen=True)
class Pose:
    x: float
    y: float
    z: float
    rz: float

    def params(self) -> dict[str, str]:
        return {k: format_number(v) for k, v in asdict(self).items()}


@dataclass
class SimPart:
    """A part on the table (or in the gripper): type id and pose of its base centre, mm and degrees."""

    id: int
    type: int
    x: float
    y: float
    rz: float = 0.0
    z: float = 0.0


@dataclass
class Faults:
    """Faults to inject, by the number of the action command (HOME/MOVEJ/MOVEL/GRIP, from 1) they hit.

    ``delay_at``: hold that command ``delay_s`` real seconds before its ACK. ``drop_at``: ACK it, start it, then
    drop the connection (the arm finishes it). ``err_at``: refuse it with ``err_code``. ``estop_at``: ACK it,
    start it, then hit the e-stop. Each fault fires once.
    """

    delay_at: int | None = None
    delay_s: float = 0.0
    drop_at: int | None = None
    err_at: int | None = None
    err_code: ErrorCode = ErrorCode.E_LIMIT
    estop_at: int | None = None


@dataclass
class _Motion:
    start: Pose
    target: Pose
    t0: float  # loop time, real seconds
    duration: float  # real seconds
    stop: asyncio.Event = field(default_factory=asyncio.Event)
    reason: str = ""

    def at(self, now: float) -> Pose:
        f = 1.0 if self.duration <= 0 else max(0.0, min(1.0, (now - self.t0) / self.duration))
        s, t = self.start, self.target
        # The wrist is a limited joint (±180°), not a free rotation: it turns through 0, never across ±180.
        return Pose(s.x + f * (t.x - s.x), s.y + f * (t.y - s.y), s.z + f * (t.z - s.z), s.rz + f * (t.rz - s.rz))


def _type_id(ref: object) -> int:
    if isinstance(ref, str) and not ref.isdigit():
        known = {t.name: t.id for t in PART_TYPES.values()}
        if ref not in known:
            raise ValueError(f"unknown part type {ref!r} (known: {', '.join(sorted(known))})")
        return known[ref]
    if isinstance(ref, int | float | str):
        return int(ref)
    raise TypeError(f"a part type is an id or a name, got {ref!r}")


def load_parts(path: str | Path) -> list[SimPart]:
    """Read initial parts from JSON: a list (or ``{"parts": [...]}``) of ``{type, x, y, rz}`` in mm.

    ``type`` may be a catalog name (``"cube"``) and ``rotation`` may stand for ``rz``, so the file of loose parts
    given to ``artgrid build --parts`` (object poses) also loads the arm (with ``--parts-units workspace``).
    """
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read parts file {path}: {exc}") from None
    items = data.get("parts") if isinstance(data, dict) else data
    if not isinstance(items, list):
        raise ValueError(f"parts file {path}: expected a list of parts")
    parts = []
    for i, item in enumerate(items):
        try:
            part = SimPart(
                id=int(item.get("id", i + 1)),
                type=_type_id(item["type"]),
                x=float(item["x"]),
                y=float(item["y"]),
                rz=float(item.get("rz", item.get("rotation", 0.0))),
            )
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"parts file {path}: part {i} is malformed ({exc})") from None
        if not all(math.isfinite(v) for v in (part.x, part.y, part.rz)):
            raise ValueError(f"parts file {path}: part {i} has a non-finite pose")
        parts.append(part)
    return parts


class SimArm:
    """The simulated arm and its table. Async methods must run on one event loop.

    Parameters
    ----------
    parts
        Initial parts on the table.
    limits
        Reach, wrist and speed limits.
    time_scale
        Simulated seconds per real second (10 runs motions ten times faster than real time).
    speed
        Default linear speed (mm/s) when a move gives no ``v``.
    world_path
        If given, a JSON file rewritten atomically with :meth:`world` on every change.
    faults
        Faults to inject.
    place_noise
        Largest slip (mm, degrees) of a released part, drawn uniformly per axis; ``seed`` seeds it.
    """

    def __init__(
        self,
        parts: Iterable[SimPart] = (),
        *,
        limits: ArmLimits | None = None,
        time_scale: float = 1.0,
        speed: float = 250.0,
        wrist_speed: float = 180.0,
        grip_time: float = 0.3,
        home: Pose = Pose(400.0, 0.0, 300.0, 0.0),
        table_z: float = 0.0,
        tol_xy: float = 3.0,
        tol_z: float = 3.0,
        tol_rz: float = 5.0,
        world_path: str | Path | None = None,
        faults: Faults | None = None,
        place_noise: tuple[float, float] = (0.0, 0.0),
        seed: int | None = None,
    ) -> None:
        if not (time_scale > 0 and speed > 0 and wrist_speed > 0 and grip_time >= 0):
            raise ValueError("time_scale, speed and wrist_speed must be positive, grip_time not negative")
        self.parts: dict[int, SimPart] = {}
        for p in parts:
            if p.id in self.parts:
                raise ValueError(f"duplicate part id {p.id}")
            self.parts[p.id] = replace(p, z=table_z)
        self.limits = limits or ArmLimits()
        self.time_scale = time_scale
        self.speed = speed
        self.wrist_speed = wrist_speed
        self.grip_time = grip_time
        self.home = home
        self.table_z = table_z
        self.tol_xy, self.tol_z, self.tol_rz = tol_xy, tol_z, tol_rz
        self.world_path = Path(world_path) if world_path else None
        self.faults = faults or Faults()
        self.place_noise = place_noise
        self._rng = random.Random(seed)
        self.gripper = "open"
        self.held: int | None = None
        self._held_turn = 0.0  # part rz minus TCP rz when taken
        self.estopped = False
        self.action_count = 0
        #: ABORTs served so far: a command held before its ACK when one arrives must not start afterwards.
        self.aborts = 0
        self._pose = home
        self._motion: _Motion | None = None
        self._gripping = False
        self._listeners: list[asyncio.Queue[Notice]] = []
        self._sim_time = 0.0  # simulated seconds of motion and gripping done
        self._save_world()

    # -- reading the world
    @property
    def moving(self) -> bool:
        return self._motion is not None or self._gripping

    def pose(self) -> Pose:
        if self._motion is not None:
            return self._motion.at(asyncio.get_running_loop().time())
        return self._pose

    def part_poses(self) -> list[SimPart]:
        """Current parts, the held one at the gripper."""
        out = []
        for p in self.parts.values():
            if p.id == self.held:
                tcp = self.pose()
                grasp = part_type(p.type).grasp_z
                p = replace(p, x=tcp.x, y=tcp.y, z=tcp.z - grasp, rz=tcp.rz + self._held_turn)
            out.append(p)
        return out

    def world(self) -> dict[str, Any]:
        """The world as JSON-ready data: parts, TCP, gripper, e-stop (mm, degrees)."""
        try:
            tcp = self.pose()
            parts = self.part_poses()
        except RuntimeError:  # no running loop (construction): nothing can be moving
            tcp, parts = self._pose, list(self.parts.values())
        return {
            "units": "mm",
            "tcp": asdict(tcp),
            "gripper": self.gripper,
            "held": self.held,
            "moving": self.moving,
            "estop": self.estopped,
            "sim_time": round(self._sim_time, 4),
            "parts": [{**asdict(p), "held": p.id == self.held} for p in parts],
        }

    def _save_world(self) -> None:
        if self.world_path is None:
            return
        write_atomically(self.world_path, json.dumps(self.world(), indent=1).encode())

    # -- notices
    def subscribe(self) -> asyncio.Queue[Notice]:
        q: asyncio.Queue[Notice] = asyncio.Queue()
        self._listeners.append(q)
        return q

    def unsubscribe(self, q: asyncio.Queue[Notice]) -> None:
        with contextlib.suppress(ValueError):
            self._listeners.remove(q)

    def _broadcast(self, notice: Notice) -> None:
        for q in self._listeners:
            q.put_nowait(notice)

    @property
    def sim_time(self) -> float:
        """Simulated seconds of motion and gripping done so far."""
        return self._sim_time

    # -- commands
    def check_ready(self) -> None:
        """Refuse an action now: ``E_ESTOP`` while the e-stop is active, ``E_BUSY`` while moving."""
        if self.estopped:
            raise ArmFault(ErrorCode.E_ESTOP, "e-stop active; send RESET")
        if self.moving:
            raise ArmFault(ErrorCode.E_BUSY, "arm is moving")

    def validate_move(self, target: Pose, v: float | None, a: float | None, linear: bool) -> None:
        """Refuse a move before it starts: e-stop, busy, reach, wrist and speed limits."""
        self.check_ready()
        problem = self.limits.check_point(target.x, target.y, target.z, target.rz) or self.limits.check_speed(v, a)
        if problem is None and linear:
            here = self.pose()
            problem = self.limits.check_line((here.x, here.y), (target.x, target.y))
        if problem is not None:
            raise ArmFault(problem.code, problem.message)

    async def move(self, target: Pose, v: float | None = None, a: float | None = None, linear: bool = True) -> bool:
        """Move the TCP to ``target``. Returns True if it got there, False if ABORT stopped it.

        Raises ArmFault when refused, or E_ESTOP when the e-stop stops it.
        """
        self.validate_move(target, v, a, linear)
        start = self.pose()
        dist = math.dist((start.x, start.y, start.z), (target.x, target.y, target.z))
        turn = abs(target.rz - start.rz)
        sim_seconds = max(dist / (v or self.speed), turn / self.wrist_speed)
        loop = asyncio.get_running_loop()
        motion = _Motion(start, target, loop.time(), sim_seconds / self.time_scale)
        self._motion = motion
        try:
            with contextlib.suppress(TimeoutError):  # asyncio.timeout: see ArmClient.request on wait_for
                async with asyncio.timeout(motion.duration):
                    await motion.stop.wait()
        finally:
            now = loop.time()
            self._pose = motion.target if not motion.stop.is_set() else motion.at(now)
            self._sim_time += min(now - motion.t0, motion.duration) * self.time_scale
            self._motion = None
            self._save_world()
        if motion.reason == "estop":
            raise ArmFault(ErrorCode.E_ESTOP, "stopped by e-stop")
        return not motion.stop.is_set()

    async def grip(self, state: str) -> dict[str, str]:
        """Open or close the gripper; returns the DONE parameters (``held=`` or ``released=``)."""
        self.check_ready()
        self._gripping = True
        try:
            await asyncio.sleep(self.grip_time / self.time_scale)
            self._sim_time += self.grip_time
        finally:
            self._gripping = False
        if self.estopped:
            raise ArmFault(ErrorCode.E_ESTOP, "stopped by e-stop")
        tcp = self._pose
        if state == "close":
            if self.gripper == "open":
                self.gripper = "closed"
                self.held = self._graspable(tcp)
                if self.held is not None:
                    self._held_turn = angle_diff(self.parts[self.held].rz, tcp.rz)
            self._save_world()
            return {"held": str(self.held) if self.held is not None else "none"}
        released = self.held
        if released is not None:
            p = self.parts[released]
            # a released part settles with a little slip, uniformly within place_noise (mm, degrees)
            ex, ey = (self._rng.uniform(-1, 1) * self.place_noise[0] for _ in range(2))
            er = self._rng.uniform(-1, 1) * self.place_noise[1]
            self.parts[released] = replace(
                p, x=tcp.x + ex, y=tcp.y + ey, z=self.table_z, rz=tcp.rz + self._held_turn + er
            )
        self.gripper, self.held, self._held_turn = "open", None, 0.0
        self._save_world()
        return {"released": str(released) if released is not None else "none"}

    def _graspable(self, tcp: Pose) -> int | None:
        best: tuple[float, int] | None = None
        for p in self.parts.values():
            d = math.hypot(p.x - tcp.x, p.y - tcp.y)
            dz = abs(tcp.z - (p.z + part_type(p.type).grasp_z))
            aligned = symmetric_rotation_error(tcp.rz, p.rz, p.type) <= self.tol_rz
            if d <= self.tol_xy and dz <= self.tol_z and aligned and (best is None or d < best[0]):
                best = (d, p.id)
        return None if best is None else best[1]

    def abort(self) -> bool:
        """Stop the motion under way where it is. Returns whether something was moving."""
        self.aborts += 1
        if self._motion is None:
            return False
        self._motion.reason = "abort"
        self._motion.stop.set()
        return True

    def trigger_estop(self) -> None:
        """Hit the emergency stop: motion stops, ``* EVT ESTOP`` goes to every client."""
        self.estopped = True
        if self._motion is not None:
            self._motion.reason = "estop"
            self._motion.stop.set()
        self._broadcast(Notice("EVT", "ESTOP"))
        self._save_world()

    def reset(self) -> None:
        if self.moving:
            raise ArmFault(ErrorCode.E_BUSY, "arm is moving")
        was = self.estopped
        self.estopped = False
        if was:
            self._broadcast(Notice("EVT", "READY"))
            self._save_world()

    def status(self) -> dict[str, str]:
        p = self.pose()
        return {
            **p.params(),
            "grip": self.gripper,
            "held": str(self.held) if self.held is not None else "none",
            "moving": "1" if self.moving else "0",
            "estop": "1" if self.estopped else "0",
        }


def _floats(params: dict[str, str], *keys: str) -> list[float | None]:
    return [float(params[k]) if k in params else None for k in keys]


class SimArmServer:
    """Serve a :class:`SimArm` on TCP. Use as ``async with SimArmServer(arm, host, port) as server``.

    ``server.port`` is the bound port (pass 0 to pick a free one).
    """

    def __init__(self, arm: SimArm, host: str = "127.0.0.1", port: int = 0, hb_interval: float = 1.0) -> None:
        self.arm = arm
        self.host = host
        self.port = port
        self.hb_interval = hb_interval
        self._server: asyncio.Server | None = None
        self._clients: set[asyncio.Task[None]] = set()
        self._writers: set[asyncio.StreamWriter] = set()
        self._jobs: set[asyncio.Task[None]] = set()
        self.connections = 0  # accepted so far
        #: the connection that controls the arm (see the protocol's take-over rule), None while nobody does
        self.controller: asyncio.StreamWriter | None = None
        #: How each verb is served; a verb without a handler (or without traits in the verb table) is answered
        #: ``ERR E_UNKNOWN``, so a verb added to the protocol but not here fails fast instead of timing out.
        self.handlers: dict[Verb, Handler] = {
            Verb.HELLO: self._hello,
            Verb.PING: self._clock,
            Verb.STATUS: self._status,
            Verb.BYE: self._clock,
            Verb.ABORT: self._abort,
            Verb.RESET: self._reset,
            Verb.GRIP: self._grip,
            Verb.HOME: self._move,
            Verb.MOVEJ: self._move,
            Verb.MOVEL: self._move,
        }

    async def start(self) -> None:
        self._server = await asyncio.start_server(self._serve, self.host, self.port)
        self.port = self._server.sockets[0].getsockname()[1]

    async def close(self) -> None:
        if self._server is not None:
            self._server.close()
        self.drop_connections()
        for task in [*self._clients, *self._jobs]:
            task.cancel()
        await asyncio.gather(*self._clients, *self._jobs, return_exceptions=True)
        if self._server is not None:
            await self._server.wait_closed()

    async def __aenter__(self) -> SimArmServer:
        await self.start()
        return self

    async def __aexit__(self, *exc: object) -> None:
        await self.close()

    def drop_connections(self) -> None:
        """Cut every client connection at once (fault injection)."""
        for w in list(self._writers):
            w.transport.abort()

    async def serve_forever(self) -> None:
        assert self._server is not None
        await self._server.serve_forever()

    async def _serve(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        assert task is not None
        self._clients.add(task)
        self._writers.add(writer)
        self.connections += 1
        conn = Connection(Role.SERVER)
        notices = self.arm.subscribe()

        def send(data: bytes) -> None:
            if not writer.is_closing():
                writer.write(data)

        def reply(r: Reply) -> None:
            with contextlib.suppress(LocalProtocolError):  # the connection closed under an answer
                send(conn.send_reply(r))

        async def pump_notices() -> None:
            while True:
                try:
                    async with asyncio.timeout(self.hb_interval):
                        notice = await notices.get()
                except TimeoutError:
                    notice = Notice("HB", params={"t": format_number(self.arm.sim_time)})
                send(conn.send_notice(notice))

        pump = asyncio.create_task(pump_notices())
        try:
            while True:
                data = await reader.read(4096)
                if not data:
                    conn.receive_eof()
                    break
                for ev in conn.receive_data(data):
                    if isinstance(ev, BadRequest):
                        send(ev.reply.serialize())
                    elif isinstance(ev, RequestReceived):
                        job = asyncio.create_task(self._handle(ev.request, reply, writer))
                        self._jobs.add(job)
                        job.add_done_callback(self._jobs.discard)
                        if ev.request.verb is Verb.BYE:
                            await job
                            return
        except (RemoteProtocolError, ConnectionError):
            pass  # peer closed mid-line or reset: nothing more to say to it
        finally:
            pump.cancel()
            self.arm.unsubscribe(notices)
            self._writers.discard(writer)
            if self.controller is writer:
                self.controller = None
            # Actions already started finish on the arm even though nobody will read their DONE.
            writer.close()
            with contextlib.suppress(ConnectionError):
                await writer.wait_closed()
            self._clients.discard(task)

    async def _handle(self, req: Request, reply: Callable[[Reply], None], writer: asyncio.StreamWriter) -> None:
        seq = req.seq
        try:
            handler = self.handlers.get(req.verb)
            traits = VERBS.get(req.verb)
            if handler is None or traits is None:
                raise ArmFault(ErrorCode.E_UNKNOWN, f"this arm does not serve {req.verb}")
            if traits.controls:
                self._claim(writer)
            if traits.action:
                await self._count_action()
            await handler(req, reply, writer)
        except ArmFault as fault:
            reply(Reply(seq, "ERR", fault.code, fault.text[:200]))

    def _claim(self, writer: asyncio.StreamWriter) -> None:
        """Make ``writer`` the controller if nobody is; E_BUSY if another connection is."""
        holder = self.controller
        if holder is None or holder is writer or holder.is_closing():
            self.controller = writer
            return
        raise ArmFault(
            ErrorCode.E_BUSY,
            "another connection controls the arm (it keeps control until BYE or disconnect; "
            "HELLO proto=1 take=1 takes over)",
        )

    async def _count_action(self) -> None:
        arm, faults = self.arm, self.arm.faults
        arm.action_count += 1
        n = arm.action_count
        if faults.err_at == n:
            faults.err_at = None
            raise ArmFault(faults.err_code, f"injected fault on action {n}")
        if faults.delay_at == n:
            faults.delay_at = None
            aborts = arm.aborts
            await asyncio.sleep(faults.delay_s)
            if arm.aborts != aborts:
                # The sender gave up on it and said ABORT: a command it never saw acknowledged must not
                # start behind its back.
                raise ArmFault(ErrorCode.E_BUSY, f"action {n} aborted before it was acknowledged")

    async def _hello(self, req: Request, reply: Callable[[Reply], None], writer: asyncio.StreamWriter) -> None:
        params = dict(req.params)
        proto = params["proto"]
        if proto != "1":
            raise ArmFault(ErrorCode.E_PARSE, f"unsupported proto {proto}; this arm speaks proto=1")
        if params.get("take") == "1" and self.controller is not writer:
            self.controller = writer
            self.arm.abort()  # the previous controller's motion stops: only the new one commands now
        reply(Reply(req.seq, "ACK"))
        reply(Reply(req.seq, "DONE", params={"proto": "1", **self.arm.limits.to_params()}))

    async def _clock(self, req: Request, reply: Callable[[Reply], None], writer: asyncio.StreamWriter) -> None:
        reply(Reply(req.seq, "ACK"))
        reply(Reply(req.seq, "DONE", params={"t": format_number(self.arm.sim_time)}))

    async def _status(self, req: Request, reply: Callable[[Reply], None], writer: asyncio.StreamWriter) -> None:
        reply(Reply(req.seq, "ACK"))
        reply(Reply(req.seq, "DONE", params=self.arm.status()))

    async def _abort(self, req: Request, reply: Callable[[Reply], None], writer: asyncio.StreamWriter) -> None:
        reply(Reply(req.seq, "ACK"))
        reply(Reply(req.seq, "DONE", params={"stopped": "1" if self.arm.abort() else "0"}))

    async def _reset(self, req: Request, reply: Callable[[Reply], None], writer: asyncio.StreamWriter) -> None:
        self.arm.reset()
        reply(Reply(req.seq, "ACK"))
        reply(Reply(req.seq, "DONE", params={"estop": "0"}))

    async def _grip(self, req: Request, reply: Callable[[Reply], None], writer: asyncio.StreamWriter) -> None:
        self.arm.check_ready()
        reply(Reply(req.seq, "ACK"))
        self._inject_after_ack(writer)
        reply(Reply(req.seq, "DONE", params=await self.arm.grip(dict(req.params)["state"])))

    async def _move(self, req: Request, reply: Callable[[Reply], None], writer: asyncio.StreamWriter) -> None:
        arm, p = self.arm, dict(req.params)
        if req.verb is Verb.HOME:
            target, linear = arm.home, False
        else:
            x, y, z, rz = (float(p[k]) for k in ("x", "y", "z", "rz"))
            target, linear = Pose(x, y, z, rz), req.verb is Verb.MOVEL
        v, a = _floats(p, "v", "a")
        arm.validate_move(target, v, a, linear)
        reply(Reply(req.seq, "ACK"))
        moving = asyncio.create_task(arm.move(target, v, a, linear))
        await asyncio.sleep(0)  # let the motion start before a fault hits it
        self._inject_after_ack(writer)
        arrived = await moving
        done = {**arm.pose().params(), "t": format_number(arm.sim_time)}
        if not arrived:
            done["stopped"] = "1"
        reply(Reply(req.seq, "DONE", params=done))

    def _inject_after_ack(self, writer: asyncio.StreamWriter) -> None:
        faults, n = self.arm.faults, self.arm.action_count
        if faults.drop_at == n:
            faults.drop_at = None
            writer.transport.abort()
        if faults.estop_at == n:
            faults.estop_at = None
            self.arm.trigger_estop()
