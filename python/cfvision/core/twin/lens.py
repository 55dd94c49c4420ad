"""Pure-Python twin of `crates/cfcore/src/geometry/lens.rs`: OpenCV's Brown, rational and
fisheye lens maps from the normalised undistorted point to the distorted one, with their
Jacobians, in the same operations and order as the Rust core (see there for the models).

Every map takes Python floats (the per-point Newton inversion; C library atan/sqrt, so the
same bits as Rust) or float64 arrays alike.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TypeVar

import numpy as np
import numpy.typing as npt

from cfvision.core.twin.checks import f64_array

F64 = npt.NDArray[np.float64]
# A float or a float64 array: the lens maps take either.
T = TypeVar("T", float, F64)
Jacobian = tuple[T, T, T, T]

LENS_MODELS = ("brown5", "rational", "fisheye")


@dataclass(frozen=True)
class LensDistortion:
    """One lens model (`LENS_MODELS`) and its coefficients in OpenCV's order for it:
    brown5 (k1, k2, p1, p2, k3), rational (k1, k2, p1, p2, k3, k4, k5, k6), fisheye
    (k1, k2, k3, k4)."""

    model: str
    coeffs: tuple[float, ...]

    @staticmethod
    def from_coeffs(dist_coeffs: object, lens_model: object = None) -> LensDistortion:
        """Checked: without a model name the count decides (4 or 5 Brown, k3 = 0 when 4;
        8 rational); a fisheye model must be named."""
        d = f64_array("dist_coeffs", dist_coeffs, (None,))
        n = len(d)
        if lens_model is None:
            if n not in (4, 5, 8):
                raise ValueError(
                    "dist_coeffs: expected 4 or 5 coefficients (brown5: k1, k2, p1, p2[, k3]), "
                    "8 (rational: k1, k2, p1, p2, k3, k4, k5, k6), or 4 with lens_model "
                    f"'fisheye'; got {n}"
                )
            model = "rational" if n == 8 else "brown5"
        elif not isinstance(lens_model, str):
            raise TypeError(f"lens_model: expected a str, got {type(lens_model).__name__}")
        elif lens_model not in LENS_MODELS:
            raise ValueError(
                f"lens_model: unknown lens model {lens_model!r}, expected one of "
                f"{list(LENS_MODELS)}"
            )
        else:
            model = lens_model
        want = {"brown5": (4, 5), "rational": (8,), "fisheye": (4,)}[model]
        if n not in want:
            what = {
                "brown5": "4 or 5 coefficients (k1, k2, p1, p2[, k3]) (or 8 for rational)",
                "rational": "8 coefficients (k1, k2, p1, p2, k3, k4, k5, k6)",
                "fisheye": "4 coefficients (k1, k2, k3, k4)",
            }[model]
            raise ValueError(
                f"dist_coeffs: the {model} lens model takes {what}, got {n} coefficients"
            )
        values = [float(v) for v in d]
        if model == "brown5":
            values += [0.0] * (5 - n)
        return LensDistortion(model, tuple(values))

    @property
    def dist_coeffs(self) -> F64:
        """The coefficients as a (N,) array."""
        return np.array(self.coeffs, dtype=np.float64)

    def apply(self, x: T, y: T, jacobian: bool) -> tuple[T, T, Jacobian[T] | None]:
        """(xd, yd) and, when asked, the Jacobian (dxd/dx, dxd/dy, dyd/dx, dyd/dy)."""
        if self.model == "fisheye":
            return _fisheye(self.coeffs, x, y, jacobian)
        r2 = x * x + y * y
        if self.model == "brown5":
            k1, k2, p1, p2, k3 = self.coeffs
            radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            # d(radial)/d(r2), times 2 for d/dx = 2x d/d(r2).
            dradial = 2.0 * (k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3)) if jacobian else 0.0
        else:
            k1, k2, p1, p2, k3, k4, k5, k6 = self.coeffs
            num = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
            den = 1.0 + r2 * (k4 + r2 * (k5 + r2 * k6))
            # At and beyond the pole there is no lens (lens.rs).
            if isinstance(den, float):
                radial = num / den if den > 0.0 else math.nan
            else:
                with np.errstate(divide="ignore", invalid="ignore"):
                    radial = np.where(den > 0.0, num / den, np.nan)
            dradial = 0.0
            if jacobian:
                dnum = 2.0 * (k1 + r2 * (2.0 * k2 + r2 * 3.0 * k3))
                dden = 2.0 * (k4 + r2 * (2.0 * k5 + r2 * 3.0 * k6))
                with np.errstate(divide="ignore", invalid="ignore"):
                    dradial = (dnum - radial * dden) / den
        return _tangential(x, y, r2, radial, dradial, p1, p2, jacobian)  # type: ignore[arg-type]


def _tangential(
    x: T, y: T, r2: T, radial: T, dradial: T, p1: float, p2: float, jacobian: bool
) -> tuple[T, T, Jacobian[T] | None]:
    """The tangential terms of the Brown and rational models on top of the radial factor."""
    xy2 = 2.0 * x * y
    xd = x * radial + p1 * xy2 + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + p2 * xy2
    if not jacobian:
        return xd, yd, None
    j00 = radial + x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
    j01 = x * y * dradial + 2.0 * p1 * x + 2.0 * p2 * y
    j11 = radial + y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
    # The mixed derivatives are equal: dxd/dy = dyd/dx.
    return xd, yd, (j00, j01, j01, j11)


def _fisheye(k: tuple[float, ...], x: T, y: T, jacobian: bool) -> tuple[T, T, Jacobian[T] | None]:
    k1, k2, k3, k4 = k
    r2 = x * x + y * y
    if isinstance(r2, float):
        if r2 == 0.0:
            # theta_d / r -> 1 at the centre; the Jacobian is the identity there.
            return x, y, ((1.0, 0.0, 0.0, 1.0) if jacobian else None)  # type: ignore[return-value]
        r = math.sqrt(r2)
        theta = math.atan(r)
    else:
        centre = r2 == 0.0
        r2 = np.where(centre, 1.0, r2)  # 1 keeps the arithmetic finite; replaced below
        r = np.sqrt(r2)
        theta = np.arctan(r)
    t2 = theta * theta
    theta_d = theta * (1.0 + t2 * (k1 + t2 * (k2 + t2 * (k3 + t2 * k4))))
    scale = theta_d / r
    if not isinstance(r2, float):
        scale = np.where(centre, 1.0, scale)
    xd, yd = scale * x, scale * y
    if not jacobian:
        return xd, yd, None
    # See lens.rs: d(scale)/dr divided by r multiplies x x, x y, y y.
    dtheta_d = 1.0 + t2 * (3.0 * k1 + t2 * (5.0 * k2 + t2 * (7.0 * k3 + t2 * 9.0 * k4)))
    g = (dtheta_d / (1.0 + r2) - scale) / r2
    if not isinstance(r2, float):
        g = np.where(centre, 0.0, g)
    j01 = g * x * y
    return xd, yd, (scale + g * x * x, j01, j01, scale + g * y * y)
