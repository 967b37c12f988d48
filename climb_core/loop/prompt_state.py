"""The perceived state as the language model reads it: compact, stable, and only what
predicates can use.

A perceived state (``Perception.perceive``) holds more than any predicate needs, and
in more digits: quaternions, joint angles, camera settings, the gripper's pose, tag
ids, floats to sixteen digits. Printed as indented JSON it was most of every prompt.
The **compact form** keeps, per object (an entry with a ``position``):

- ``position``: ``[x, y, z]`` in metres, rounded to the millimetre;
- ``yaw``: the rotation about the vertical axis in radians, rounded to 0.01, read
  from the ``orientation`` quaternion ``[qx, qy, qz, qw]``;
- ``tilt``: the angle in radians between the object's most vertical axis and the
  vertical, rounded to 0.01, shown only when it is :data:`TILT_SHOWN_RAD` or more (a
  cube lying on another face counts as upright);
- ``size``: once for all objects when they share it (said in the note above the JSON,
  left out of the entries), else in each entry, rounded to the millimetre;
- every other entry that is a name, a flag or a number (``level``), numbers rounded to
  the millimetre, except the perception's own bookkeeping and what the task text
  already says (:data:`DROPPED_OBJECT_KEYS`: tag ids, reprojection errors, the
  quaternion itself, colours).

The ``gripper`` entry keeps ``open`` and ``holding`` (an object's name, or null). The
top-level entries no predicate can use (:data:`DROPPED_TOP_KEYS`: joints, camera,
simulator time) are left out; the grounding prompt's note names what was left out
(its functions can still read it), the PDDL prompts' note does not.

Grounding functions read the state the same way: :func:`grounding_state` is the full
perceived state with ``yaw`` and ``tilt`` added to every object that has an
orientation, so that every key the prompt shows is a key of the state the functions
get (unrounded there, and ``size`` in every entry).

No silent truncation: a compact form longer than the prompt's budget
(:data:`STATE_BUDGET_CHARS`) is summarised by rule, and the note says which rule: first
every object is cut to its position, then, if that is still too long, the objects
beyond the budget are named without their values. The JSON is always whole.
"""

from __future__ import annotations

import json
import math
from typing import Any, Mapping

import attrs

#: Top-level entries no predicate can use: the arm's joints, camera settings, time.
DROPPED_TOP_KEYS = frozenset({"joints", "camera", "time", "sim_time", "sim_time_s", "timestamp", "step"})
#: Entries of an object that are the perception's bookkeeping, not the object's state.
DROPPED_OBJECT_KEYS = frozenset({"orientation", "tag_id", "reprojection_px", "snapped", "detections", "seen",
                                 "colour", "color"})
#: What the compact form shows of the gripper.
GRIPPER_KEYS = ("open", "holding")
#: A tilt below this (radians) is upright, and not shown.
TILT_SHOWN_RAD = 0.05
#: The longest compact state a prompt takes, in characters (about 2,000 tokens).
STATE_BUDGET_CHARS = 6000


def _mm(value: float) -> float:
    # "+ 0.0" turns -0.0 into 0.0: the same position prints the same way.
    return round(float(value), 3) + 0.0


def _rad(value: float) -> float:
    return round(float(value), 2) + 0.0


def yaw_of(q) -> float:
    """The rotation about the vertical (z) axis, in radians, of quaternion ``[qx, qy, qz, qw]``."""
    x, y, z, w = (float(v) for v in q)
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def tilt_of(q) -> float:
    """The angle in radians between the most vertical of the object's three axes and the
    vertical, for quaternion ``[qx, qy, qz, qw]``: 0 for an upright cube, and for one
    lying on another face."""
    x, y, z, w = (float(v) for v in q)
    norm = math.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    # The z components of the rotated x, y and z axes (the bottom row of the rotation matrix).
    row = (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y))
    return math.acos(min(1.0, max(abs(v) for v in row)))


def _quaternion(value: Any) -> tuple[float, ...] | None:
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, (list, tuple)) and len(value) == 4 and all(isinstance(v, (int, float)) for v in value):
        return tuple(float(v) for v in value)
    return None


def is_object(key: str, value: Any) -> bool:
    """Whether a state entry is an object (a mapping with a position), not the gripper."""
    return key != "gripper" and isinstance(value, Mapping) and "position" in value


def grounding_state(state: Mapping[str, Any]) -> dict[str, Any]:
    """The state grounding functions get: the full perceived state, with ``yaw`` and
    ``tilt`` (radians) added to every object that has an ``orientation`` quaternion and
    does not report them itself."""
    out: dict[str, Any] = {}
    for key, value in state.items():
        if is_object(key, value):
            q = _quaternion(value.get("orientation"))
            if q is not None:
                value = dict(value)
                value.setdefault("yaw", yaw_of(q))
                value.setdefault("tilt", tilt_of(q))
        out[key] = value
    return out


def _plain(value: Any) -> Any:
    """A JSON value, numbers rounded to the millimetre; ``None`` for what is not data."""
    if hasattr(value, "tolist"):
        value = value.tolist()
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int):
        return value
    if isinstance(value, float):
        return _mm(value)
    if isinstance(value, (list, tuple)) and all(isinstance(v, (int, float, str, bool)) or v is None for v in value):
        return [_plain(v) for v in value]
    return None


@attrs.frozen
class CompactState:
    """The compact form of one state: the entries to print, and what the note says."""

    entries: tuple[tuple[str, Any], ...]
    shared_size: tuple[float, ...] | None
    dropped: tuple[str, ...]
    objects: int


def compact(state: Mapping[str, Any]) -> CompactState:
    """The compact form of ``state`` (see the module docstring for its rules)."""
    entries = []
    dropped = set()
    sizes = set()
    objects = [k for k, v in state.items() if is_object(k, v)]
    for key in objects:
        size = _plain(state[key].get("size"))
        sizes.add(tuple(size) if isinstance(size, list) else None)
    shared = next(iter(sizes)) if len(sizes) == 1 and None not in sizes and objects else None
    for key, value in state.items():
        if key in DROPPED_TOP_KEYS:
            dropped.add(key)
        elif key == "gripper" and isinstance(value, Mapping):
            entries.append((key, {k: _plain(value.get(k)) for k in GRIPPER_KEYS if k in value}))
            dropped.update(f"gripper {k}" for k in value if k not in GRIPPER_KEYS)
        elif is_object(key, value):
            entries.append((key, _object(value, shared, dropped)))
        else:
            plain = _plain(value)
            if plain is None and value is not None:
                dropped.add(key)
            else:
                entries.append((key, plain))
    return CompactState(tuple(entries), shared, tuple(sorted(dropped)), len(objects))


def _object(value: Mapping[str, Any], shared, dropped: set) -> dict[str, Any]:
    out: dict[str, Any] = {"position": [_mm(v) for v in _plain(value["position"]) or []]}
    q = _quaternion(value.get("orientation"))
    yaw = value.get("yaw", yaw_of(q) if q is not None else None)
    tilt = value.get("tilt", tilt_of(q) if q is not None else None)
    if isinstance(yaw, (int, float)):
        out["yaw"] = _rad(yaw)
    if isinstance(tilt, (int, float)) and tilt >= TILT_SHOWN_RAD:
        out["tilt"] = _rad(tilt)
    for key, v in value.items():
        if key in ("position", "yaw", "tilt") or (key == "size" and shared is not None):
            continue
        if key in DROPPED_OBJECT_KEYS:
            dropped.add(key if key != "orientation" else "quaternions")
            continue
        plain = _plain(v)
        if plain is None and v is not None:
            dropped.add(key)
        else:
            out[key] = plain
    return out


def _line(key: str, value: Any) -> str:
    # No spaces: a third fewer tokens than JSON's default separators, as readable.
    return json.dumps(key) + ":" + json.dumps(value, separators=(",", ":"))


def _json(entries) -> str:
    # One entry per line: a model reads an object's values together.
    return "{\n" + ",\n".join(_line(k, v) for k, v in entries) + "\n}"


def _note(form: CompactState, summary: str, name_dropped: bool) -> str:
    parts = ["position = centre [x,y,z] in m (z up, table z=0), to 1 mm", "yaw = rad about z, to 0.01",
             f"tilt = rad from upright, only if >= {TILT_SHOWN_RAD}"]
    if form.shared_size is not None:
        parts.append(f"every size = {json.dumps(list(form.shared_size), separators=(',', ':'))}")
    if any(k == "gripper" for k, _ in form.entries):
        parts.append("gripper: open, held object or null")
    text = "Continuous state, compact form: " + "; ".join(parts) + "."
    if form.dropped and name_dropped:
        text += " Not shown: " + ", ".join(form.dropped) + "."
    return text + (f"\n{summary}" if summary else "")


def state_json(state: Mapping[str, Any], budget_chars: int = STATE_BUDGET_CHARS, name_dropped: bool = True) -> str:
    """The compact state, with its note, as the prompts show it; summarised by rule
    when longer than ``budget_chars`` (see the module docstring).

    :param name_dropped: the note names the entries left out; the grounding prompt does
        (its functions can read them), the PDDL prompts need not."""
    form = compact(state)
    body = _json(form.entries)
    summary = ""
    if len(body) > budget_chars:
        cut = tuple((k, {"position": v["position"]} if is_object(k, state[k]) else v) for k, v in form.entries)
        body = _json(cut)
        summary = (f"Summarised to stay within the prompt's budget of {budget_chars} characters: every object shows only "
                   f"its position (the state has {form.objects} objects).")
        if len(body) > budget_chars:
            # Objects in the state's order while they fit; the other entries always. The
            # room left counts the other entries and the names of objects left out.
            objects = [k for k, _ in cut if is_object(k, state[k])]
            room = budget_chars - 4 - sum(len(_line(k, v)) + 2 for k, v in cut if k not in objects) \
                - sum(len(k) + 1 for k in objects)
            kept, left, size = [], [], 0
            for k, v in cut:
                line = len(_line(k, v)) + 2
                if k in objects and (left or size + line > room):
                    left.append(k)
                    continue
                kept.append((k, v))
                size += line if k in objects else 0
            body = _json(kept)
            summary = (f"Summarised to stay within the prompt's budget of {budget_chars} characters: every object shows only "
                       f"its position, and {len(left)} of the {form.objects} objects are left out: {' '.join(left)}.")
    return _note(form, summary, name_dropped) + "\n```json\n" + body + "\n```"
