"""A fake UR at the interface boundary: stand-ins for ``rtde_control.RTDEControlInterface``,
``rtde_receive.RTDEReceiveInterface`` and the Robotiq URCap socket (a thread on
127.0.0.1 speaking the ASCII protocol), all backed by one small kinematic robot.

The fake robot (:class:`FakeUR`) keeps a TCP pose and a scene of blocks. An
asynchronous ``moveL`` advances a step each time the driver polls it, so a test can
raise a protective or emergency stop in the middle of a motion
(``stop_on_move=(k, "protective")``). Closing the gripper catches the block whose
centre is between the fingertips; opening it lets the block fall straight down onto
the highest support under it (the table or block tops). No physics beyond that.

Used by the tests and by ``interface: fake`` of the ``ur`` environment (for trying a
spec end to end without a robot). :func:`install` puts fake ``rtde_control`` and
``rtde_receive`` modules into ``sys.modules``, where the driver imports them.
"""

from __future__ import annotations

import math
import socket
import sys
import threading
import types
from typing import Any, Mapping

from climb_ur.arm import down_pose

SIZE = 0.05
#: Safety modes as the controller reports them.
SAFETY_NORMAL, SAFETY_PROTECTIVE_STOP, SAFETY_ROBOT_EMERGENCY_STOP = 1, 3, 7


class FakeUR:
    """The fake robot's state: TCP, motion in progress, stops, gripper, scene."""

    def __init__(self, blocks: Mapping[str, Mapping[str, Any]] | None = None, step_m: float = 0.05):
        self.tcp = down_pose(0.30, 0.0, 0.30)
        self.q = [0.0, -1.57, 1.57, -1.57, -1.57, 0.0]
        self.blocks: dict[str, dict[str, Any]] = {k: dict(v, position=list(v["position"])) for k, v in (blocks or {}).items()}
        self.step_m = step_m
        self.start: list[float] | None = None
        self.target: list[float] | None = None
        self.steps_left = 0
        self.steps_total = 0
        self.progress = -1
        self.moves = 0
        self.commands: list[tuple] = []  # every call the fake received, in order
        self.protective = False
        self.emergency = False
        #: (k, kind): the k-th moveL (1-based) hits a stop halfway; kind "protective" or "emergency".
        self.stop_on_move: tuple[int, str] | None = None
        self.width = 0.085
        self.held: str | None = None
        self.obj = 3
        self.lock = threading.RLock()

    # ------------------------------------------------------------------ motion

    def start_move(self, pose, speed, accel) -> bool:
        with self.lock:
            if self.protective or self.emergency:
                return False
            self.moves += 1
            self.commands.append(("moveL", [round(v, 5) for v in pose], speed, accel))
            self.start, self.target = list(self.tcp), [float(v) for v in pose]
            d = math.dist(self.start[:3], self.target[:3])
            self.steps_total = self.steps_left = max(2, math.ceil(d / self.step_m))
            self.progress = 0
            return True

    def tick(self) -> None:
        with self.lock:
            if self.target is None or self.protective or self.emergency:
                return
            if self.stop_on_move and self.stop_on_move[0] == self.moves and self.steps_left <= self.steps_total // 2:
                kind = self.stop_on_move[1]
                self.stop_on_move = None
                if kind == "emergency":
                    self.emergency = True
                else:
                    self.protective = True
                self.target, self.progress = None, -1
                return
            self.steps_left -= 1
            f = 1 - self.steps_left / self.steps_total
            self.tcp = [s + (t - s) * f for s, t in zip(self.start, self.target)]
            if self.steps_left <= 0:
                self.tcp, self.target, self.progress = list(self.target), None, -1
            self._carry()

    def stop(self) -> None:
        with self.lock:
            self.commands.append(("stopL",))
            self.target, self.progress = None, -1

    def _carry(self) -> None:
        if self.held is not None:
            b = self.blocks[self.held]
            b["position"] = [self.tcp[0], self.tcp[1], self.tcp[2] - self._held_offset]

    # ------------------------------------------------------------------ gripper

    def close_fingers(self) -> tuple[float, int]:
        with self.lock:
            x, y, z = self.tcp[:3]
            for name, b in self.blocks.items():
                p = b["position"]
                if math.hypot(p[0] - x, p[1] - y) < 0.015 and abs(p[2] - z) < SIZE / 2:
                    self.held, self._held_offset = name, z - p[2]
                    self.width, self.obj = SIZE, 2
                    return self.width, self.obj
            self.width, self.obj = 0.0, 3
            return self.width, self.obj

    def open_fingers(self, width: float) -> tuple[float, int]:
        with self.lock:
            if self.held is not None and width > SIZE + 0.002:
                name, self.held = self.held, None
                self._drop(name)
            self.width, self.obj = width, (2 if self.held else 3)
            return self.width, self.obj

    def _drop(self, name: str) -> None:
        p = self.blocks[name]["position"]
        support = 0.0
        for other, b in self.blocks.items():
            q = b["position"]
            if other != name and q[2] < p[2] and abs(q[0] - p[0]) < SIZE * 0.9 and abs(q[1] - p[1]) < SIZE * 0.9:
                support = max(support, q[2] + SIZE / 2)
        p[2] = support + SIZE / 2

    def state(self) -> dict[str, Any]:
        return {k: {**v, "position": [round(c, 5) for c in v["position"]]} for k, v in self.blocks.items()}


# --------------------------------------------------------------------------- RTDE stand-ins

#: The fake robot a fake interface built by host name talks to (tests replace it).
ROBOTS: dict[str, FakeUR] = {}


def robot_for(host: str) -> FakeUR:
    if host not in ROBOTS:
        ROBOTS[host] = FakeUR()
    return ROBOTS[host]


class FakeRTDEControlInterface:
    """The calls of ``rtde_control.RTDEControlInterface`` the driver makes."""

    def __init__(self, hostname: str, *args, **kwargs):
        self.robot = robot_for(hostname)
        self.connected = True

    def moveL(self, pose, speed: float = 0.25, acceleration: float = 1.2, asynchronous: bool = False) -> bool:
        ok = self.robot.start_move(pose, speed, acceleration)
        if ok and not asynchronous:
            while self.robot.target is not None:
                self.robot.tick()
        return ok

    def getAsyncOperationProgress(self) -> int:
        self.robot.tick()
        return self.robot.progress

    def stopL(self, a: float = 10.0, asynchronous: bool = False) -> None:
        self.robot.stop()

    def isConnected(self) -> bool:
        return self.connected

    def disconnect(self) -> None:
        self.connected = False

    def stopScript(self) -> None:
        pass


class FakeRTDEReceiveInterface:
    """The calls of ``rtde_receive.RTDEReceiveInterface`` the driver makes."""

    def __init__(self, hostname: str, *args, **kwargs):
        self.robot = robot_for(hostname)

    def getActualTCPPose(self) -> list[float]:
        return list(self.robot.tcp)

    def getActualQ(self) -> list[float]:
        return list(self.robot.q)

    def isProtectiveStopped(self) -> bool:
        return self.robot.protective

    def isEmergencyStopped(self) -> bool:
        return self.robot.emergency

    def getSafetyMode(self) -> int:
        if self.robot.emergency:
            return SAFETY_ROBOT_EMERGENCY_STOP
        return SAFETY_PROTECTIVE_STOP if self.robot.protective else SAFETY_NORMAL

    def isConnected(self) -> bool:
        return True

    def disconnect(self) -> None:
        pass


def install() -> None:
    """Put fake ``rtde_control`` / ``rtde_receive`` modules where the driver imports them."""
    control = types.ModuleType("rtde_control")
    control.RTDEControlInterface = FakeRTDEControlInterface  # type: ignore[attr-defined]
    receive = types.ModuleType("rtde_receive")
    receive.RTDEReceiveInterface = FakeRTDEReceiveInterface  # type: ignore[attr-defined]
    sys.modules["rtde_control"], sys.modules["rtde_receive"] = control, receive


# --------------------------------------------------------------------------- Robotiq socket


class FakeRobotiqServer:
    """A thread on 127.0.0.1 speaking the Robotiq URCap protocol, backed by a :class:`FakeUR`.

    ``SET POS`` starts a motion: the next ``GET OBJ`` answers 0 (moving), the one after
    the result. ``received`` lists every line received.
    """

    def __init__(self, robot: FakeUR | None = None, port: int = 0, open_width_m: float = 0.085):
        self.robot = robot or FakeUR()
        self.open_width_m = open_width_m
        self.vars = {"ACT": 0, "GTO": 0, "POS": 0, "SPE": 255, "FOR": 100, "STA": 0, "OBJ": 3, "PRE": 0}
        self.received: list[str] = []
        self._moving = 0
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind(("127.0.0.1", port))
        self._sock.listen(4)
        self.port = self._sock.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="fake-robotiq", daemon=True)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        try:
            self._sock.close()
        except OSError:
            pass

    def _serve(self) -> None:
        self._sock.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _ = self._sock.accept()
            except (socket.timeout, OSError):
                continue
            threading.Thread(target=self._client, args=(conn,), daemon=True).start()

    def _client(self, conn: socket.socket) -> None:
        buf = b""
        with conn:
            conn.settimeout(0.5)
            while not self._stop.is_set():
                try:
                    chunk = conn.recv(1024)
                except socket.timeout:
                    continue
                except OSError:
                    return
                if not chunk:
                    return
                buf += chunk
                while b"\n" in buf:
                    line, _, buf = buf.partition(b"\n")
                    reply = self.answer(line.decode("ascii", "replace").strip())
                    conn.sendall((reply + "\n").encode("ascii"))

    def answer(self, line: str) -> str:
        self.received.append(line)
        parts = line.split()
        if len(parts) == 3 and parts[0] == "SET" and parts[1] in self.vars and parts[2].lstrip("-").isdigit():
            var, value = parts[1], int(parts[2])
            self.vars[var] = value
            if var == "ACT" and value == 1:
                self.vars["STA"] = 3
            if var == "POS" and self.vars["GTO"] == 1 and self.vars["STA"] == 3:
                self._move(value)
            return "ack"
        if len(parts) == 2 and parts[0] == "GET" and parts[1] in self.vars:
            if parts[1] == "OBJ" and self._moving:
                self._moving -= 1
                return "OBJ 0"
            return f"{parts[1]} {self.vars[parts[1]]}"
        return "?"

    def _move(self, pos: int) -> None:
        self.vars["PRE"] = pos
        width = self.open_width_m * (1 - pos / 255)
        if pos >= 200:
            got, obj = self.robot.close_fingers()
        else:
            got, obj = self.robot.open_fingers(width)
        self.vars["POS"] = round(255 * (1 - got / self.open_width_m))
        self.vars["OBJ"] = obj
        self._moving = 1
