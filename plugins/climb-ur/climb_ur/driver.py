"""The real arm: :class:`URArm`, an :class:`climb_ur.arm.ArmInterface` over ``ur_rtde``.

Every motion command goes through one gate, :meth:`URArm.move_to`:

1. the target and the speed and acceleration are checked against the
   :class:`~climb_ur.arm.SafetyLimits` (workspace box, caps): a command that breaks a
   limit is refused, with which limit and by how much, and never sent;
2. the robot is checked for a protective or emergency stop (or another non-normal
   safety mode); a stopped robot gets no command;
3. in dry run the command is recorded (``sent: false``) and the arm's *virtual* pose
   moves to the target, so the next command is checked from there; nothing is sent;
4. otherwise ``moveL(pose, speed, accel, asynchronous=True)`` is sent and the receive
   interface polled every ``poll_s`` until the move ends; a stop seen while polling
   sends ``stopL`` and raises :class:`~climb_ur.arm.RobotStopped` with the reason.

Every command (sent, dry-run or refused) is appended to ``log`` (dicts, JSON-ready).
"""

from __future__ import annotations

import math
import time
from typing import Any, Callable

from climb_ur.arm import GripperState, MotionFailed, RobotStopped, SafetyLimits, SafetyRefusal, down_pose, fmt

#: UR safety modes (``RTDEReceiveInterface.getSafetyMode()``).
SAFETY_MODES = {
    1: "normal", 2: "reduced", 3: "protective stop", 4: "recovery", 5: "safeguard stop",
    6: "system emergency stop", 7: "robot emergency stop", 8: "violation", 9: "fault",
    10: "validate joint id", 11: "undefined safety mode", 12: "automatic mode safeguard stop",
    13: "system three position enabling stop",
}
RUNNING_SAFETY_MODES = (1, 2)


class VirtualGripper:
    """The gripper of a dry run: commands are recorded, the fingers "close on an object"."""

    def __init__(self, log: list, open_width_m: float = 0.085):
        self.log, self.open_width_m = log, open_width_m
        self._state = GripperState(True, open_width_m, False)

    def activate(self) -> None:
        pass

    def grasp(self) -> bool:
        self.log.append({"cmd": "gripper", "gripper": "close", "sent": False})
        self._state = GripperState(False, 0.05, True)  # assumed: nothing was sent
        return True

    def release(self, width: float | None = None) -> None:
        w = self.open_width_m if width is None else width
        self.log.append({"cmd": "gripper", "gripper": "open", "width": round(w, 4), "sent": False})
        self._state = GripperState(w >= self.open_width_m - 0.005, w, False)

    def state(self) -> GripperState:
        return self._state

    def close(self) -> None:
        pass


class URArm:
    """A UR arm and its gripper, commanded in Cartesian space, every command checked.

    :param control: an ``RTDEControlInterface`` (``None`` in dry run: nothing is sent).
    :param receive: an ``RTDEReceiveInterface`` (``None``: no robot to read, dry run only).
    :param gripper: a :class:`climb_ur.robotiq.RobotiqGripper` or a :class:`VirtualGripper`.
    :param limits: the safety limits every command is checked against.
    :param dry_run: record and check commands, send none.
    :param speed: the default tool speed (m/s).
    :param accel: the default tool acceleration (m/s^2).
    :param poll_s: seconds between polls of the receive interface during a move.
    :param timeout_s: a move that has not ended after this is stopped and fails.
    :param start_pose: the virtual pose of a dry run without a robot to read.
    :param sleep: the sleep function (tests pass a no-op).
    """

    def __init__(self, control: Any, receive: Any, gripper: Any, limits: SafetyLimits, dry_run: bool = True,
                 speed: float = 0.15, accel: float = 0.5, poll_s: float = 0.008, timeout_s: float = 30.0,
                 start_pose: list[float] | None = None, log: list | None = None,
                 sleep: Callable[[float], None] = time.sleep, tolerance_m: float = 0.005):
        if not dry_run and control is None:
            raise ValueError("a UR arm that moves needs a control interface")
        self.control, self.receive, self.gripper, self.limits = control, receive, gripper, limits
        self.dry_run, self.speed, self.accel = dry_run, speed, accel
        self.poll_s, self.timeout_s, self.sleep, self.tolerance_m = poll_s, timeout_s, sleep, tolerance_m
        self.log: list = log if log is not None else []
        self._virtual = list(start_pose) if start_pose is not None else None
        if dry_run and self._virtual is None:
            self._virtual = self._actual() if receive is not None else down_pose(0.30, 0.0, 0.30)

    # ------------------------------------------------------------------ reading

    def _actual(self) -> list[float]:
        return [float(v) for v in self.receive.getActualTCPPose()]

    def tcp_pose(self) -> list[float]:
        if self.dry_run:
            return list(self._virtual)
        return self._actual()

    def joints(self) -> list[float]:
        if self.receive is None:
            return []
        try:
            return [float(v) for v in self.receive.getActualQ()]
        except Exception:
            return []

    def stop_reason(self) -> str | None:
        """Why the robot is stopped (``None`` when it runs normally or there is no robot to read)."""
        r = self.receive
        if r is None:
            return None
        if getattr(r, "isEmergencyStopped", None) and r.isEmergencyStopped():
            return "the robot is in an emergency stop"
        if getattr(r, "isProtectiveStopped", None) and r.isProtectiveStopped():
            return "the robot is in a protective stop"
        if getattr(r, "getSafetyMode", None):
            mode = int(r.getSafetyMode())
            if mode not in RUNNING_SAFETY_MODES:
                return f"the robot's safety mode is {mode} ({SAFETY_MODES.get(mode, 'unknown')})"
        return None

    def check_stop(self, doing: str) -> None:
        reason = self.stop_reason()
        if reason:
            raise RobotStopped(f"{reason} ({doing}); the task is aborted: clear the stop on the teach pendant, "
                               "check the cell, then run again")

    # ------------------------------------------------------------------ moving

    def move_to(self, pose, speed: float | None = None, accel: float | None = None) -> None:
        pose = [float(v) for v in pose]
        speed = self.speed if speed is None else float(speed)
        accel = self.accel if accel is None else float(accel)
        entry = {"cmd": "moveL", "pose": [round(v, 5) for v in pose], "speed": speed, "accel": accel}
        try:
            self.limits.check(pose, speed, accel)
        except SafetyRefusal as exc:
            self.log.append({**entry, "sent": False, "refused": str(exc)})
            raise
        self.check_stop(f"before moveL to {fmt(pose[:3])}")
        if self.dry_run:
            self.log.append({**entry, "sent": False, "dry_run": True})
            self._virtual = pose
            return
        self.log.append({**entry, "sent": True})
        if self.control.moveL(pose, speed, accel, True) is False:
            self.check_stop(f"moveL to {fmt(pose[:3])} was rejected")
            raise MotionFailed(f"the controller rejected moveL to {fmt(pose[:3])}")
        start = time.monotonic()
        polls = 0
        while True:
            self.sleep(self.poll_s)
            polls += 1
            done = self.control.getAsyncOperationProgress() < 0
            reason = self.stop_reason()  # read after the progress: a move ended by a stop is a stop
            if reason:
                self._stop()
                raise RobotStopped(f"{reason} during moveL to {fmt(pose[:3])}; the task is aborted: clear the stop "
                                   "on the teach pendant, check the cell, then run again")
            if done:
                break
            if time.monotonic() - start > self.timeout_s:
                self._stop()
                raise MotionFailed(f"moveL to {fmt(pose[:3])} did not finish within {self.timeout_s:.0f} s; stopped")
        got = self._actual()
        off = math.dist(got[:3], pose[:3])
        if off > self.tolerance_m:
            self.check_stop(f"after moveL to {fmt(pose[:3])}")
            raise MotionFailed(f"moveL to {fmt(pose[:3])} stopped {off * 1000:.0f} mm short, at {fmt(got[:3])}")

    def _stop(self) -> None:
        try:
            self.control.stopL(2.0)
        except Exception:  # a stopped controller may refuse; it is stopped either way
            pass
        self.log.append({"cmd": "stopL", "sent": True})

    # ------------------------------------------------------------------ gripper

    def grasp(self) -> bool:
        self.check_stop("before closing the gripper")
        if not self.dry_run:
            self.log.append({"cmd": "gripper", "gripper": "close", "sent": True})
        return bool(self.gripper.grasp())

    def release(self, width: float | None = None) -> None:
        self.check_stop("before opening the gripper")
        if not self.dry_run:
            self.log.append({"cmd": "gripper", "gripper": "open", "width": width, "sent": True})
        self.gripper.release(width)

    def gripper_state(self) -> GripperState:
        return self.gripper.state()

    def close(self) -> None:
        for part in (self.gripper,):
            try:
                part.close()
            except Exception:
                pass
        for iface in (self.control, self.receive):
            if iface is not None:
                try:
                    if iface is self.control:
                        iface.stopScript()
                    iface.disconnect()
                except Exception:
                    pass
