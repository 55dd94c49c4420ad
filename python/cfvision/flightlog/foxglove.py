"""The messages of flight.mcap: Foxglove's own schemas, JSON-encoded, and the flight's own.

Foxglove reads its well-known schemas (foxglove.CompressedImage, foxglove.PoseInFrame) in any
of its encodings; the JSON one needs no code generation or protobuf runtime, only the JSON
Schema below, written after Foxglove's published schemas (github.com/foxglove/schemas,
schemas/jsonschema). Times are {sec, nsec}; bytes are base64 strings, as that encoding says.
"""

from __future__ import annotations

import base64
import math
from collections.abc import Mapping, Sequence
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt

from cfvision.frames import yaw_in_marker_from_relative

JPEG_QUALITY = 80
MARKER_FRAME = "marker"  # the marker frame M (docs/frames.md): x out of the face, z up

_TIME = {
    "type": "object",
    "properties": {"sec": {"type": "integer", "minimum": 0}, "nsec": {"type": "integer"}},
}
_VECTOR3 = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z")},
}
_QUATERNION = {
    "type": "object",
    "properties": {k: {"type": "number"} for k in ("x", "y", "z", "w")},
}

COMPRESSED_IMAGE = {
    "title": "foxglove.CompressedImage",
    "description": "A compressed image",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"},
        "format": {"type": "string"},
    },
}
POSE_IN_FRAME = {
    "title": "foxglove.PoseInFrame",
    "description": "A timestamped pose for an object or reference frame in 3D space",
    "type": "object",
    "properties": {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "pose": {
            "type": "object",
            "properties": {"position": _VECTOR3, "orientation": _QUATERNION},
        },
    },
}
_CELL = {"type": ["number", "string", "boolean", "null"]}


def tick_schema(columns: Sequence[str]) -> dict[str, Any]:
    """One flight.csv row as JSON: a number, text, a flag or null (no value) per column."""
    return {
        "title": "cfvision.Tick",
        "description": "One control-loop tick: the columns of flight.csv",
        "type": "object",
        "properties": {c: _CELL for c in columns},
    }


MISSION_STATE = {
    "title": "cfvision.MissionState",
    "description": "The mission state, logged when it changes",
    "type": "object",
    "properties": {
        "t_s": {"type": "number"},
        "state": {"type": "string"},
        "event": {"type": "string"},
    },
}


def time_ns(t_s: float) -> int:
    """Mission-clock seconds as an MCAP time (ns; the clock's start is 0, never before)."""
    return max(0, round(t_s * 1e9))


def stamp(t_ns: int) -> dict[str, int]:
    return {"sec": t_ns // 1_000_000_000, "nsec": t_ns % 1_000_000_000}


def cell(value: Any) -> Any:
    """A row's value as JSON: NaN and infinities (no value) are null, numpy scalars plain."""
    if isinstance(value, np.generic):
        value = value.item()
    if value is None or isinstance(value, bool | int | str):
        return value
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    return str(value)


def number(row: Mapping[str, Any], key: str) -> float:
    """A row's number, NaN where it has none."""
    value = cell(row.get(key))
    return float(value) if isinstance(value, int | float) else math.nan


def compressed_image(image: npt.NDArray[np.uint8], t_ns: int) -> dict[str, Any]:
    """A frame as a JPEG foxglove.CompressedImage (OpenCV lets go of the GIL meanwhile)."""
    ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    if not ok:
        raise ValueError(f"cannot encode a {image.shape} frame as JPEG")
    return {
        "timestamp": stamp(t_ns),
        "frame_id": "camera",
        "data": base64.b64encode(jpeg.tobytes()).decode("ascii"),
        "format": "jpeg",
    }


def pose_in_frame(
    t_ns: int, position: Sequence[float], yaw_rad: float, frame_id: str = MARKER_FRAME
) -> dict[str, Any]:
    """A foxglove.PoseInFrame at `position`, turned by `yaw_rad` about z."""
    x, y, z = position
    return {
        "timestamp": stamp(t_ns),
        "frame_id": frame_id,
        "pose": {
            "position": {"x": x, "y": y, "z": z},
            "orientation": {
                "x": 0.0,
                "y": 0.0,
                "z": math.sin(yaw_rad / 2),
                "w": math.cos(yaw_rad / 2),
            },
        },
    }


def vehicle_pose(row: Mapping[str, Any], t_ns: int) -> dict[str, Any] | None:
    """The filtered vehicle pose of a row in M (as the Rerun view draws it), or None."""
    p = [number(row, k) for k in ("est_forward_m", "est_lateral_m", "est_up_m")]
    yaw_rel = number(row, "est_yaw_rad")
    if not all(math.isfinite(v) for v in (*p, yaw_rel)):
        return None
    return pose_in_frame(t_ns, p, yaw_in_marker_from_relative(yaw_rel))


def marker_pose(t_ns: int) -> dict[str, Any]:
    """The marker in its own frame: at the origin, facing +x (where the 3-D panel draws it)."""
    return pose_in_frame(t_ns, (0.0, 0.0, 0.0), 0.0)
