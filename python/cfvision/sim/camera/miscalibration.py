"""The calibration the mission is given, apart from the lens the simulated camera sees through.

A real calibration is an estimate: what the mission is told differs from the lens by what the
calibration could not pin down. `CalibrationUncertainty` (the scenario's
`[camera.calibration_error]` table) gives the standard deviation of each such error; `perturbed`
draws one set of errors for a seed and applies it to the true calibration. The renderer keeps
the true lens; the detector, the pose and the core get the perturbed one. All sigmas are 0 by
default: the mission is told the lens exactly.

A careful ChArUco calibration at 640 x 480 leaves about 0.3-0.5 % of focal length and 1-2 px of
principal point (the 1-sigma `stdDeviationsIntrinsics` OpenCV's `calibrateCameraExtended`
reports for a board seen well across the frame; see Hagemann et al., "Inferring bias and
uncertainty in camera calibration", IJCV 2022, arXiv:2107.13484, for how far such estimates
are to be trusted) and a few hundredths on k1 and k2.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from cfvision.config_fields import check_fields, ranged
from cfvision.vision.calibration import CameraCalibration

# Second word of the calibration error's generator seed (apart from the renderer's streams).
CALIBRATION_STREAM = 0xCA11


@dataclass(frozen=True)
class CalibrationUncertainty:
    """Standard deviations of the errors of the calibration the mission is given; each error
    is drawn once per flight (per trial), normal with that sigma."""

    focal_rel: float = ranged(
        0.0, 0.0, 0.05, "relative error of the focal length, one draw for fx and fy together"
    )
    aspect_rel: float = ranged(0.0, 0.0, 0.01, "relative error of fy against fx")
    principal_px: float = ranged(
        0.0, 0.0, 20.0, "error of the principal point, cx and cy drawn apart", unit="px"
    )
    k1: float = ranged(0.0, 0.0, 0.2, "additive error of the radial coefficient k1")
    k2: float = ranged(0.0, 0.0, 0.2, "additive error of the radial coefficient k2")

    def __post_init__(self) -> None:
        try:
            check_fields(self, "scenario.camera.calibration_error.")
        except TypeError as exc:
            raise ValueError(str(exc)) from None

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> CalibrationUncertainty:
        names = [f.name for f in fields(cls)]
        for key in data:
            if key not in names:
                raise ValueError(
                    f"scenario.camera.calibration_error.{key}: unknown key; one of {sorted(names)}"
                )
        return cls(**dict(data))

    @property
    def active(self) -> bool:
        return any(getattr(self, f.name) != 0.0 for f in fields(self))


NO_CALIBRATION_ERROR = CalibrationUncertainty()


@dataclass(frozen=True)
class DrawnError:
    """One draw of the errors: the told calibration is the true one with these applied."""

    focal_rel: float = 0.0
    aspect_rel: float = 0.0
    cx_px: float = 0.0
    cy_px: float = 0.0
    k1: float = 0.0
    k2: float = 0.0

    def as_dict(self) -> dict[str, float]:
        return dataclasses.asdict(self)


def draw(error: CalibrationUncertainty, seed: int) -> DrawnError:
    """The errors of the flight with `seed` (the same seed, the same errors)."""
    if not error.active:
        return DrawnError()
    z = np.random.default_rng([abs(int(seed)), CALIBRATION_STREAM]).standard_normal(6)
    return DrawnError(
        focal_rel=float(error.focal_rel * z[0]),
        aspect_rel=float(error.aspect_rel * z[1]),
        cx_px=float(error.principal_px * z[2]),
        cy_px=float(error.principal_px * z[3]),
        k1=float(error.k1 * z[4]),
        k2=float(error.k2 * z[5]),
    )


def apply(calibration: CameraCalibration, drawn: DrawnError) -> CameraCalibration:
    """`calibration` with the drawn errors: fx scaled by 1 + focal_rel, fy by (1 + focal_rel)
    (1 + aspect_rel), the principal point moved, k1 and k2 added to."""
    if drawn == DrawnError():
        return calibration
    K = calibration.camera_matrix.copy()
    scale = 1.0 + drawn.focal_rel
    K[0, 0] *= scale
    K[0, 1] *= scale
    K[1, 1] *= scale * (1.0 + drawn.aspect_rel)
    K[0, 2] += drawn.cx_px
    K[1, 2] += drawn.cy_px
    dist = np.array(calibration.dist_coeffs, dtype=np.float64).reshape(-1).copy()
    dist[0] += drawn.k1
    dist[1] += drawn.k2
    name = f"{calibration.name} (miscalibrated)" if calibration.name else "miscalibrated"
    return CameraCalibration(K, dist, calibration.image_size, name=name, model=calibration.model)


def perturbed(
    calibration: CameraCalibration, error: CalibrationUncertainty, seed: int
) -> tuple[CameraCalibration, DrawnError]:
    """The calibration the mission is told for the flight with `seed`, and the errors drawn."""
    drawn = draw(error, seed)
    return apply(calibration, drawn), drawn
