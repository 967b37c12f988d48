"""A Robotiq 2F gripper through the URCap's socket protocol (TCP port 63352 on the robot).

The URCap speaks ASCII lines: ``SET ACT 1`` (activate), ``SET GTO 1`` (go to the
requested position), ``SET POS n`` / ``SET SPE n`` / ``SET FOR n`` (0-255), each
answered ``ack``; ``GET POS`` -> ``POS n``, ``GET OBJ`` -> ``OBJ n`` (0 moving, 1
stopped on an object while opening, 2 stopped on an object while closing, 3 at the
requested position, no object), ``GET STA`` -> ``STA n`` (3: activated).

Position 0 is fully open (85 mm for a 2F-85), 255 fully closed; the width in metres is
taken as linear in between (``open_width_m * (1 - pos / 255)``), which is close enough
to choose an opening; object detection comes from ``OBJ``, not from the width.
"""

from __future__ import annotations

import socket
import time

from climb_ur.arm import GripperState, MotionFailed


class RobotiqGripper:
    """One connection to the gripper's URCap socket."""

    def __init__(self, host: str, port: int = 63352, timeout_s: float = 5.0, open_width_m: float = 0.085,
                 speed: int = 255, force: int = 100, poll_s: float = 0.01):
        self.host, self.port, self.timeout_s = host, port, timeout_s
        self.open_width_m, self.speed, self.force, self.poll_s = open_width_m, speed, force, poll_s
        self._sock: socket.socket | None = None
        self._buf = b""
        self.last_obj = 3

    # ------------------------------------------------------------------ protocol

    def connect(self) -> None:
        try:
            self._sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        except OSError as exc:
            raise MotionFailed(f"cannot reach the Robotiq gripper at {self.host}:{self.port}: {exc}") from None

    def close(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None

    def _line(self, text: str) -> str:
        if self._sock is None:
            self.connect()
        assert self._sock is not None
        try:
            self._sock.sendall((text + "\n").encode("ascii"))
            while b"\n" not in self._buf:
                chunk = self._sock.recv(1024)
                if not chunk:
                    raise MotionFailed(f"the Robotiq gripper closed the connection after {text!r}")
                self._buf += chunk
        except socket.timeout:
            raise MotionFailed(f"the Robotiq gripper did not answer {text!r} within {self.timeout_s} s") from None
        line, _, self._buf = self._buf.partition(b"\n")
        return line.decode("ascii", "replace").strip()

    def set(self, var: str, value: int) -> None:
        reply = self._line(f"SET {var} {int(value)}")
        if reply != "ack":
            raise MotionFailed(f"the Robotiq gripper answered {reply!r} to SET {var} {value}")

    def get(self, var: str) -> int:
        reply = self._line(f"GET {var}")
        name, _, value = reply.partition(" ")
        if name != var:
            raise MotionFailed(f"the Robotiq gripper answered {reply!r} to GET {var}")
        try:
            return int(value)
        except ValueError:
            raise MotionFailed(f"the Robotiq gripper answered {reply!r} to GET {var}") from None

    # ------------------------------------------------------------------ gripper

    def activate(self) -> None:
        """Activate (when not yet active) and set speed and force."""
        if self.get("STA") != 3:
            self.set("ACT", 1)
            deadline = time.monotonic() + self.timeout_s
            while self.get("STA") != 3:
                if time.monotonic() > deadline:
                    raise MotionFailed("the Robotiq gripper did not finish activating")
                time.sleep(self.poll_s)
        self.set("GTO", 1)
        self.set("SPE", self.speed)
        self.set("FOR", self.force)

    def move(self, pos: int) -> tuple[int, int]:
        """Go to position ``pos`` (0 open .. 255 closed) and wait; ``(position, OBJ)``."""
        self.set("POS", max(0, min(255, int(pos))))
        deadline = time.monotonic() + self.timeout_s
        while True:
            obj = self.get("OBJ")
            if obj != 0:
                break
            if time.monotonic() > deadline:
                raise MotionFailed(f"the Robotiq gripper was still moving to {pos} after {self.timeout_s} s")
            time.sleep(self.poll_s)
        self.last_obj = obj
        return self.get("POS"), obj

    def width_to_pos(self, width: float) -> int:
        return round(255 * (1 - max(0.0, min(self.open_width_m, width)) / self.open_width_m))

    def pos_to_width(self, pos: int) -> float:
        return self.open_width_m * (1 - pos / 255)

    def grasp(self) -> bool:
        _pos, obj = self.move(255)
        return obj == 2

    def release(self, width: float | None = None) -> None:
        self.move(0 if width is None else self.width_to_pos(width))

    def state(self) -> GripperState:
        pos = self.get("POS")
        obj = self.get("OBJ")
        return GripperState(open=pos < 20, width=self.pos_to_width(pos), object_detected=obj in (1, 2))
