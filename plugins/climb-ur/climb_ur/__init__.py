"""CLIMB on Universal Robots arms: the ``ur`` skill library (written once, over the
Cartesian :class:`climb_ur.arm.ArmInterface`) and the ``ur`` environment (ur_rtde, a
Robotiq gripper, a camera), which never moves hardware unless told twice."""

__version__ = "0.1.0"
