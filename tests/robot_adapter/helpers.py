"""Helpers the robot adapter tests share. Import them as
``from tests.robot_adapter.helpers import KIN, ROBOT``.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Any

import numpy as np
from rosbags.typesys import Stores, get_typestore

from robot_adapter.description import load_robot
from robot_adapter.kinematics import Kinematics
from robot_adapter.transforms import make_transform, rot_z

#: The simulated IBM Clean Room Robot and its kinematics (no test changes them).
ROBOT = load_robot("crr")
KIN = Kinematics(ROBOT)
#: The part on the table in the program tests, and a point on it the views look at.
OBJECT2WORLD = make_transform(rot_z(0.3), [0.5, 0.4, 0.05])
TARGET = np.array([0.05, 0.04, 0.025])

#: ROS 2 Humble's message definitions (rosbags' type store).
TS = get_typestore(Stores.ROS2_HUMBLE)


# ---------------------------------------------------------------- strict dict -> message
def _msgtype(annotation: str) -> str | None:
    m = re.fullmatch(r"(\w+?)__(msg)__(\w+)", annotation)
    return f"{m.group(1)}/{m.group(2)}/{m.group(3)}" if m else None


def to_message(msgtype: str, d: Any) -> Any:
    """Build the rosbags message of ``msgtype`` from a dict, refusing any missing or extra key
    and any value of the wrong type (what ROS 2 ``set_message_fields`` refuses too)."""
    cls = TS.types[msgtype]
    fields = [f for f in dataclasses.fields(cls) if f.name != "__msgtype__"]
    assert isinstance(d, dict), (msgtype, d)
    assert set(d) == {f.name for f in fields}, (msgtype, sorted(d), [f.name for f in fields])
    kw = {}
    for f in fields:
        v, ann = d[f.name], str(f.type)
        if (sub := _msgtype(ann)) is not None:
            kw[f.name] = to_message(sub, v)
        elif (m := re.fullmatch(r"list\[(.+)\]", ann)) is not None:
            assert isinstance(v, list), (f.name, v)
            inner = m.group(1)
            if (sub := _msgtype(inner)) is not None:
                kw[f.name] = [to_message(sub, x) for x in v]
            else:
                assert inner == "str" and all(isinstance(x, str) for x in v), (f.name, v)
                kw[f.name] = list(v)
        elif ann.startswith("np.ndarray"):
            assert isinstance(v, list), (f.name, ann)
            if "float64" in ann:
                assert all(isinstance(x, float) for x in v), (f.name, v)
                kw[f.name] = np.array(v, dtype=np.float64)
            else:
                assert "uint32" in ann and all(isinstance(x, int) and 0 <= x < 2**32 for x in v), (f.name, v)
                kw[f.name] = np.array(v, dtype=np.uint32)
        elif ann == "float":
            assert isinstance(v, float), (f.name, v)
            kw[f.name] = v
        elif ann == "int":
            assert isinstance(v, int) and not isinstance(v, bool), (f.name, v)
            kw[f.name] = v
        elif ann == "str":
            assert isinstance(v, str), (f.name, v)
            kw[f.name] = v
        else:  # pragma: no cover - a field type these messages do not have
            raise AssertionError(f"unexpected field type {ann} in {msgtype}")
    return cls(**kw)


def from_message(msg: Any) -> Any:
    """The message as plain JSON values (the inverse of :func:`to_message`)."""
    if isinstance(msg, np.ndarray):
        return [float(x) if msg.dtype.kind == "f" else int(x) for x in msg]
    if isinstance(msg, list):
        return [from_message(x) for x in msg]
    if dataclasses.is_dataclass(msg):
        return {f.name: from_message(getattr(msg, f.name)) for f in dataclasses.fields(msg)
                if f.name != "__msgtype__"}
    return msg
