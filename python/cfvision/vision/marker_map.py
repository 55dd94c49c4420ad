"""A map of markers: each marker's pose in the map frame, which is the object frame O of one
of them (the origin marker). `cfvision map` builds it by bundle adjustment; the per-frame core
localises against every mapped marker in view at once.

Frames (docs/frames.md): a marker's object frame O is OpenCV's (x right, y up in the marker's
plane, z out of its face); its corners are (-h, h, 0), (h, h, 0), (h, -h, 0), (-h, -h, 0).
`R_map_O` and `t_map_O` carry points from a marker's O into the map frame.

The file is YAML, read with ``yaml.safe_load``:

    dictionary: ARUCO_MIP_36h12
    origin_id: 24
    reprojection_rms_px: 0.31      # of the bundle adjustment that built it (optional)
    views: 180                     # how many views it used (optional)
    markers:
      - id: 24
        length_m: 0.2
        rvec: [0.0, 0.0, 0.0]      # Rodrigues vector of R_map_O
        t_m: [0.0, 0.0, 0.0]       # t_map_O
        sigma_t_m: [0.0, 0.0, 0.0] # 1-sigma of t_map_O per map axis (optional)
        sigma_angle_deg: 0.0       # 1-sigma of the rotation angle (optional)
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import yaml

from cfvision.config_files import FileInputError, read_text

F64 = npt.NDArray[np.float64]


class MarkerMapError(ValueError):
    """A marker map (file or value) is missing, malformed or inconsistent."""


def _rotation(rvec: npt.ArrayLike) -> F64:
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64).reshape(3, 1))
    return np.asarray(R, dtype=np.float64)


def _rvec(R: F64) -> F64:
    rvec, _ = cv2.Rodrigues(np.asarray(R, dtype=np.float64))
    return np.asarray(rvec, dtype=np.float64).reshape(3)


@dataclass(frozen=True)
class MapMarker:
    """One marker of the map: its id, side length and pose in the map frame."""

    marker_id: int
    length_m: float
    R_map_O: F64 = field(default_factory=lambda: np.eye(3))
    t_map_O: F64 = field(default_factory=lambda: np.zeros(3))
    sigma_t_m: F64 = field(default_factory=lambda: np.zeros(3))
    sigma_angle_deg: float = 0.0

    def __post_init__(self) -> None:
        name = f"marker {self.marker_id}"
        if not (isinstance(self.marker_id, int) and self.marker_id >= 0):
            raise MarkerMapError(f"marker id must be a non-negative integer, got {self.marker_id}")
        if not (math.isfinite(self.length_m) and 0.005 <= self.length_m <= 5.0):
            raise MarkerMapError(f"{name}: length_m must be in [0.005, 5] m, got {self.length_m}")
        R = np.array(self.R_map_O, dtype=np.float64)
        t = np.array(self.t_map_O, dtype=np.float64).reshape(-1)
        s = np.array(self.sigma_t_m, dtype=np.float64).reshape(-1)
        if R.shape != (3, 3) or not np.all(np.isfinite(R)):
            raise MarkerMapError(f"{name}: R_map_O must be a finite 3x3 rotation")
        if np.abs(R.T @ R - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0.0:
            raise MarkerMapError(f"{name}: R_map_O is not a rotation")
        if t.shape != (3,) or not np.all(np.isfinite(t)):
            raise MarkerMapError(f"{name}: t_map_O must be 3 finite numbers")
        if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s < 0.0):
            raise MarkerMapError(f"{name}: sigma_t_m must be 3 finite numbers >= 0")
        if not (math.isfinite(self.sigma_angle_deg) and self.sigma_angle_deg >= 0.0):
            raise MarkerMapError(f"{name}: sigma_angle_deg must be >= 0")
        for attr, value in (("R_map_O", R), ("t_map_O", t), ("sigma_t_m", s)):
            value.setflags(write=False)
            object.__setattr__(self, attr, value)

    def corners_O(self) -> F64:
        """The outer corners (4, 3) in the marker's own frame, OpenCV order."""
        h = self.length_m / 2.0
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def corners_map(self) -> F64:
        """The outer corners (4, 3) in the map frame, OpenCV order."""
        return self.corners_O() @ self.R_map_O.T + self.t_map_O


@dataclass(frozen=True)
class MarkerMap:
    """Markers of one dictionary, posed in the frame of the origin marker."""

    dictionary: str
    origin_id: int
    markers: tuple[MapMarker, ...]
    reprojection_rms_px: float = float("nan")
    views: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "markers", tuple(self.markers))
        ids = [m.marker_id for m in self.markers]
        if not ids:
            raise MarkerMapError("a marker map needs at least one marker")
        if len(set(ids)) != len(ids):
            raise MarkerMapError(f"marker ids must be unique, got {sorted(ids)}")
        if self.origin_id not in ids:
            raise MarkerMapError(f"origin_id {self.origin_id} is not one of the markers {ids}")
        origin = self.marker(self.origin_id)
        if np.abs(origin.R_map_O - np.eye(3)).max() > 1e-9 or np.abs(origin.t_map_O).max() > 1e-9:
            raise MarkerMapError(f"the origin marker {self.origin_id} must sit at the identity")

    @property
    def ids(self) -> tuple[int, ...]:
        return tuple(m.marker_id for m in self.markers)

    def marker(self, marker_id: int) -> MapMarker:
        for m in self.markers:
            if m.marker_id == marker_id:
                return m
        raise MarkerMapError(f"marker {marker_id} is not in the map (ids {list(self.ids)})")

    def relative_to(self, marker_id: int) -> MarkerMap:
        """The same map with `marker_id` as its origin (every pose re-expressed in its frame);
        the per-frame core flies relative to the target marker, so it takes the map this way."""
        ref = self.marker(marker_id)
        R_ref_map = ref.R_map_O.T
        moved = []
        for m in self.markers:
            R = R_ref_map @ m.R_map_O
            t = R_ref_map @ (m.t_map_O - ref.t_map_O)
            if m.marker_id == marker_id:
                R, t = np.eye(3), np.zeros(3)
            moved.append(
                MapMarker(m.marker_id, m.length_m, R, t, np.abs(R_ref_map) @ m.sigma_t_m,
                          m.sigma_angle_deg)
            )  # fmt: skip
        return MarkerMap(self.dictionary, marker_id, tuple(moved), self.reprojection_rms_px,
                         self.views)  # fmt: skip

    # --- file ------------------------------------------------------------------------------
    def to_mapping(self) -> dict[str, Any]:
        out: dict[str, Any] = {"dictionary": self.dictionary, "origin_id": self.origin_id}
        if math.isfinite(self.reprojection_rms_px):
            out["reprojection_rms_px"] = round(float(self.reprojection_rms_px), 4)
        if self.views:
            out["views"] = int(self.views)
        out["markers"] = [
            {
                "id": m.marker_id,
                "length_m": float(m.length_m),
                "rvec": [round(float(v), 9) for v in _rvec(m.R_map_O)],
                "t_m": [round(float(v), 9) for v in m.t_map_O],
                "sigma_t_m": [round(float(v), 9) for v in m.sigma_t_m],
                "sigma_angle_deg": round(float(m.sigma_angle_deg), 6),
            }
            for m in self.markers
        ]
        return out

    def save(self, path: str | Path) -> None:
        p = Path(path)
        if p.suffix.lower() not in (".yaml", ".yml"):
            raise MarkerMapError(f"marker map file {p}: extension must be .yaml or .yml")
        p.write_text(
            yaml.safe_dump(self.to_mapping(), sort_keys=False, default_flow_style=None),
            encoding="utf-8",
        )

    @classmethod
    def load(cls, path: str | Path) -> MarkerMap:
        src = str(path)
        try:
            text = read_text(path)
        except FileInputError as exc:
            raise MarkerMapError(f"marker map file {exc}") from None
        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise MarkerMapError(f"marker map file {src}: not YAML ({exc})") from None
        try:
            return cls.from_mapping(data)
        except MarkerMapError as exc:
            raise MarkerMapError(f"marker map file {src}: {exc}") from None

    @classmethod
    def from_mapping(cls, data: object) -> MarkerMap:
        if not isinstance(data, Mapping):
            raise MarkerMapError("expected a mapping with dictionary, origin_id and markers")
        unknown = set(data) - {"dictionary", "origin_id", "reprojection_rms_px", "views",
                               "markers"}  # fmt: skip
        if unknown:
            raise MarkerMapError(f"unknown keys {sorted(map(str, unknown))}")
        for key in ("dictionary", "origin_id", "markers"):
            if key not in data:
                raise MarkerMapError(f"missing key {key!r}")
        entries = data["markers"]
        if not isinstance(entries, list):
            raise MarkerMapError("markers: expected a list")
        return cls(
            dictionary=_string("dictionary", data["dictionary"]),
            origin_id=_integer("origin_id", data["origin_id"]),
            markers=tuple(_marker_from(i, e) for i, e in enumerate(entries)),
            reprojection_rms_px=_number("reprojection_rms_px",
                                        data.get("reprojection_rms_px", float("nan"))),
            views=_integer("views", data.get("views", 0)),
        )  # fmt: skip


def _string(key: str, value: object) -> str:
    if not isinstance(value, str) or not value:
        raise MarkerMapError(f"{key}: expected a name, got {value!r}")
    return value


def _integer(key: str, value: object) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise MarkerMapError(f"{key}: expected an integer >= 0, got {value!r}")
    return value


def _number(key: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MarkerMapError(f"{key}: expected a number, got {value!r}")
    return float(value)


def _vector(key: str, value: object) -> F64:
    if not isinstance(value, list | tuple) or len(value) != 3:
        raise MarkerMapError(f"{key}: expected 3 numbers, got {value!r}")
    out = np.array([_number(key, v) for v in value])
    if not np.all(np.isfinite(out)):
        raise MarkerMapError(f"{key}: expected finite numbers, got {value!r}")
    return out


def _marker_from(index: int, entry: object) -> MapMarker:
    where = f"markers[{index}]"
    if not isinstance(entry, Mapping):
        raise MarkerMapError(f"{where}: expected a mapping")
    unknown = set(entry) - {"id", "length_m", "rvec", "t_m", "sigma_t_m", "sigma_angle_deg"}
    if unknown:
        raise MarkerMapError(f"{where}: unknown keys {sorted(map(str, unknown))}")
    for key in ("id", "length_m", "rvec", "t_m"):
        if key not in entry:
            raise MarkerMapError(f"{where}: missing key {key!r}")
    return MapMarker(
        marker_id=_integer(f"{where}.id", entry["id"]),
        length_m=_number(f"{where}.length_m", entry["length_m"]),
        R_map_O=_rotation(_vector(f"{where}.rvec", entry["rvec"])),
        t_map_O=_vector(f"{where}.t_m", entry["t_m"]),
        sigma_t_m=_vector(f"{where}.sigma_t_m", entry.get("sigma_t_m", [0.0, 0.0, 0.0])),
        sigma_angle_deg=_number(f"{where}.sigma_angle_deg", entry.get("sigma_angle_deg", 0.0)),
    )


def single_marker_map(dictionary: str, marker_id: int, length_m: float) -> MarkerMap:
    """The map of one marker at its own origin: what a flight without a map file localises
    against."""
    return MarkerMap(dictionary, marker_id, (MapMarker(marker_id, length_m),))


def maps_agree(a: Iterable[MapMarker], b: MarkerMap) -> list[tuple[int, float, float]]:
    """(id, position error in m, angle error in deg) of each marker of `a` against `b`."""
    out = []
    for m in a:
        ref = b.marker(m.marker_id)
        dR = ref.R_map_O.T @ m.R_map_O
        angle = math.degrees(math.acos(max(-1.0, min(1.0, (np.trace(dR) - 1.0) / 2.0))))
        out.append((m.marker_id, float(np.linalg.norm(m.t_map_O - ref.t_map_O)), angle))
    return out
