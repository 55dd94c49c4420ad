"""Camera calibration: the pinhole matrix and the lens model (Brown, rational or fisheye).

(Over 600 lines, as the project's files rarely are: the calibration and the readers of its
file formats share one set of checks, each naming the file and the key, so they stay in one
module.)

Files are read in the two forms the project meets:

- OpenCV FileStorage (YAML with a ``%YAML`` header, XML, or JSON), exactly as
  ``cv2.FileStorage`` writes them; read with ``cv2.FileStorage`` itself, never a generic YAML
  loader, because those files carry ``!!opencv-matrix`` tags.
- The thesis-style YAML (plain ``camera_matrix`` and ``dist_coeff`` as nested lists, the form
  the thesis's calibration script dumped), read with ``yaml.safe_load`` so no tag can build an
  arbitrary object.

Anything wrong with a file becomes a `CalibrationError` naming the file and the key.

A file may say which lens model it holds (``model``: brown5, rational or fisheye, as
`cfvision calibrate` writes; ROS's ``distortion_model`` spellings too). `read_lens_file` and
`CameraCalibration.load` read all three (a rational file whose extra terms are zero is Brown).
A file without the key is Brown (4, 5 coefficients) or rational (8, 12, 14 with the terms
beyond the eighth zero), as OpenCV's lengths say; a fisheye file must name its model, its 4
coefficients look like Brown's.

The camera model of all of cfvision (renderer, detector, refinement, pose, both backends) is
the full camera matrix with its skew and one of the three lens models (`vision.lens_models`;
the core takes the model's name as ``lens_model`` next to ``dist_coeffs``):

    (xd, yd) = lens(x, y; dist_coeffs)               x = X/Z, y = Y/Z in the camera frame
    u = fx xd + skew yd + cx,   v = fy yd + cy

OpenCV's own point functions (`projectPoints`, `undistortPoints`, `solvePnP`) read only fx,
fy, cx, cy and drop K[0, 1]; with the thesis calibration (skew -0.263 px) that moves a point
by up to about 0.27 px at the top and bottom of the image. Where OpenCV is the reference
(tests), its projection with an identity K gives the distorted normalised (xd, yd), and the
full K is applied by hand. See docs/frames.md, "Camera model".
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import numpy.typing as npt
import yaml

from cfvision.config_files import FileInputError, read_text
from cfvision.core.twin.geometry import CameraModel
from cfvision.vision import lens_models

F64 = npt.NDArray[np.float64]

# Accepted spellings of each entry, first match wins (OpenCV's calibration sample, ROS
# camera_info, common tutorials, the thesis script).
CAMERA_MATRIX_KEYS = ("camera_matrix", "cameraMatrix", "K")
DIST_COEFFS_KEYS = ("distortion_coefficients", "dist_coeffs", "dist_coeff", "distCoeffs", "D")
IMAGE_WIDTH_KEYS = ("image_width", "imageWidth")
IMAGE_HEIGHT_KEYS = ("image_height", "imageHeight")
IMAGE_SIZE_KEYS = ("image_size", "imageSize")
MODEL_KEYS = ("model", "distortion_model")

DEFAULT_IMAGE_SIZE = (640, 480)
# OpenCV's models have 4, 5, 8, 12 or 14 coefficients; we model the first five (Brown) or
# eight (rational). Longer vectors are accepted only when the higher terms are zero.
N_BROWN = 5
ACCEPTED_DIST_LENGTHS = (4, 5, 8, 12, 14)
# A calibration file is a few hundred bytes; refuse to parse something huge by mistake.
MAX_FILE_BYTES = 1 << 20
MAX_IMAGE_SIDE_PX = 16384


class CalibrationError(ValueError):
    """A calibration file or value is missing, malformed or out of range."""


def _readonly(array: npt.ArrayLike, shape: tuple[int, ...]) -> F64:
    out = np.array(array, dtype=np.float64).reshape(shape)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class CameraCalibration:
    """Intrinsics of one camera: K (3x3, with skew in K[0, 1]) and the lens model `model`
    (`lens_models.MODELS`) with its coefficients in OpenCV's order: brown5 k1 k2 p1 p2 k3,
    rational k1 k2 p1 p2 k3 k4 k5 k6, fisheye k1 k2 k3 k4.

    `image_size` is (width, height) in pixels, the resolution K belongs to.
    """

    camera_matrix: F64
    dist_coeffs: F64
    image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE
    name: str = ""
    model: str = "brown5"

    def __post_init__(self) -> None:
        src = "CameraCalibration"
        K = _as_matrix(self.camera_matrix, src, "camera_matrix")
        try:
            model = lens_models.model_name(self.model)
        except ValueError as exc:
            raise CalibrationError(f"{src}: model: {exc}") from None
        D = _as_dist(self.dist_coeffs, src, "dist_coeffs", model)
        size = _as_size(self.image_size, src)
        _check_intrinsics(K, size, src)
        object.__setattr__(self, "camera_matrix", _readonly(K, (3, 3)))
        object.__setattr__(self, "dist_coeffs", _readonly(D, (D.size,)))
        object.__setattr__(self, "image_size", size)
        object.__setattr__(self, "name", str(self.name))
        object.__setattr__(self, "model", model)

    # --- the numbers -------------------------------------------------------------------
    @property
    def fx(self) -> float:
        return float(self.camera_matrix[0, 0])

    @property
    def fy(self) -> float:
        return float(self.camera_matrix[1, 1])

    @property
    def cx(self) -> float:
        return float(self.camera_matrix[0, 2])

    @property
    def cy(self) -> float:
        return float(self.camera_matrix[1, 2])

    @property
    def skew(self) -> float:
        return float(self.camera_matrix[0, 1])

    @property
    def width(self) -> int:
        return self.image_size[0]

    @property
    def height(self) -> int:
        return self.image_size[1]

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, CameraCalibration):
            return NotImplemented
        return (
            np.array_equal(self.camera_matrix, other.camera_matrix)
            and np.array_equal(self.dist_coeffs, other.dist_coeffs)
            and self.image_size == other.image_size
            and self.name == other.name
            and self.model == other.model
        )

    def __hash__(self) -> int:
        return hash(
            (
                self.camera_matrix.tobytes(),
                self.dist_coeffs.tobytes(),
                self.image_size,
                self.name,
                self.model,
            )
        )

    # --- the lens model ------------------------------------------------------------------
    # The full K, skew included, as everywhere in cfvision (module docstring); OpenCV's point
    # functions drop the skew, so they match these only for skew = 0.
    # The polynomial itself is the core's (its numpy twin, which takes arrays).
    @functools.cached_property
    def _lens(self) -> CameraModel:
        return CameraModel.from_arrays(
            np.array(self.camera_matrix), np.array(self.dist_coeffs, dtype=np.float64), self.model
        )

    def pixels_from_normalized(self, xy: npt.ArrayLike) -> F64:
        """Distorted pixels (N, 2) of normalised image points (x/z, y/z) (N, 2):
        u = fx xd + skew yd + cx, v = fy yd + cy with (xd, yd) the distorted point."""
        pts = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        u, v = self._lens.distort(pts[:, 0], pts[:, 1])
        return np.stack([u, v], axis=1)

    def distorted_normalized_from_pixels(self, pixels: npt.ArrayLike) -> F64:
        """K^-1 (with skew) of pixels (N, 2): the distorted normalised points (xd, yd)."""
        px = np.asarray(pixels, dtype=np.float64).reshape(-1, 2)
        xd, yd = self._lens.distorted_norm_of_pixel(px[:, 0], px[:, 1])
        return np.stack([xd, yd], axis=1)

    def project(self, points_C: npt.ArrayLike) -> F64:
        """Pixels (N, 2) of 3D points (N, 3) in the camera frame (z > 0)."""
        pts = np.asarray(points_C, dtype=np.float64).reshape(-1, 3)
        return self.pixels_from_normalized(pts[:, :2] / pts[:, 2:3])

    def normalized_from_pixels(
        self, pixels: npt.ArrayLike, iterations: int = 20
    ) -> tuple[F64, npt.NDArray[np.bool_]]:
        """Inverts the lens model by Newton's method: normalised points (N, 2) and whether
        each converged to a point where the model is still one-to-one (a strongly distorting
        polynomial folds back beyond some radius; pixels out there have no ray). Points the
        plain iteration leaves short (a wide lens's periphery) are solved again one by one
        with the core's backtracking Newton."""
        dn = self.distorted_normalized_from_pixels(pixels)
        xd, yd = dn[:, 0], dn[:, 1]
        x, y = xd.copy(), yd.copy()
        lens = self._lens
        det = np.ones_like(x)
        for _ in range(iterations):
            fx_, fy_ = lens.distort_norm(x, y)
            j00, j01, j10, j11 = lens.distort_jacobian(x, y)
            det = j00 * j11 - j01 * j10
            safe = np.where(np.abs(det) > 1e-12, det, 1e-12)
            ex, ey = fx_ - xd, fy_ - yd
            x = x - (j11 * ex - j01 * ey) / safe
            y = y - (j00 * ey - j10 * ex) / safe
            # keep diverging points bounded; they are flagged below
            np.clip(x, -1e3, 1e3, out=x)
            np.clip(y, -1e3, 1e3, out=y)
        with np.errstate(all="ignore"):  # a diverged point is NaN: flagged below
            fx_, fy_ = lens.distort_norm(x, y)
            err = np.hypot(fx_ - xd, fy_ - yd)
        ok = (err < 1e-9) & (det > 0.0) & (np.hypot(x, y) <= self.max_valid_radius())
        if self.model != "brown5":
            for i in np.nonzero(~ok)[0].tolist():
                out = lens.undistort(*(float(c) for c in np.asarray(pixels).reshape(-1, 2)[i]))
                if not isinstance(out, str) and math.hypot(*out) <= self.max_valid_radius():
                    x[i], y[i] = out
                    ok[i] = True
        return np.stack([x, y], axis=1), ok

    def max_valid_radius(self) -> float:
        """The normalised radius up to which the radial part of the model keeps increasing
        (inf if it always does), i.e. where the model is one-to-one: for Brown's
        r(1 + k1 r^2 + k2 r^4 + k3 r^6) the root of its slope, else `lens_models.fold_radius`."""
        if self.model != "brown5":
            return lens_models.fold_radius(self.model, self.dist_coeffs)[0]
        k1, _, _, _, k3 = (float(c) for c in self.dist_coeffs)
        k2 = float(self.dist_coeffs[1])
        # d/dr of r*rad(r^2) = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 with s = r^2
        roots = np.roots([7.0 * k3, 5.0 * k2, 3.0 * k1, 1.0])
        real = [float(r.real) for r in roots if abs(r.imag) < 1e-12 and r.real > 0.0]
        return math.sqrt(min(real)) if real else math.inf

    # --- construction -------------------------------------------------------------------
    @classmethod
    def thesis_default(cls) -> CameraCalibration:
        """The thesis's calibration (section 5.1, 85 images of an ArUco board, 640x480)."""
        fx, fy, cx, cy, skew = 248.1442, 244.0496, 308.4223, 255.1080, -0.2630
        K = np.array([[fx, skew, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        D = np.array([0.2141, -0.2542, -0.0035, 0.0015, -0.0708])
        return cls(K, D, (640, 480), name="thesis_5_1")

    @classmethod
    def default(cls) -> CameraCalibration:
        """The calibration used where none is given: the thesis camera, modelled over its
        whole frame (`thesis_whole_frame`; the thesis's own Brown fit is `thesis_default`)."""
        return cls.thesis_whole_frame()

    def sees_square(self, side_m: float, distance_m: float, margin_px: float = 8.0) -> bool:
        """Whether a square of `side_m`, face on and centred on the optical axis at
        `distance_m`, has its corners inside the frame (by `margin_px`) and well inside the
        lens model's one-to-one field (9/10 of its radius): where a marker can be measured."""
        if not (math.isfinite(side_m) and math.isfinite(distance_m) and distance_m > 0.0):
            raise ValueError(
                f"side_m, distance_m: must be finite, distance > 0, got {side_m}, {distance_m}"
            )
        h = 0.5 * side_m / distance_m
        corners = np.array([[-h, -h], [h, -h], [h, h], [-h, h]])
        if math.hypot(h, h) > 0.9 * self.max_valid_radius():
            return False
        px = self.pixels_from_normalized(corners)
        inside = (
            (px[:, 0] >= margin_px)
            & (px[:, 0] <= self.width - 1 - margin_px)
            & (px[:, 1] >= margin_px)
            & (px[:, 1] <= self.height - 1 - margin_px)
        )
        return bool(np.all(np.isfinite(px)) and np.all(inside))

    @classmethod
    def thesis_whole_frame(cls) -> CameraCalibration:
        """The thesis camera with a rational lens model that is one-to-one over the whole
        640x480 frame: the thesis's K and tangential terms, and a radial factor fitted to the
        thesis's Brown model out to 0.7 of its fold (r <= 0.69, about 170 px from the
        principal point; within 0.04 px there), continued beyond as a concave curve whose
        slope dr_d/dr stays above 0.25 (a wide-angle lens's periphery). The Brown model
        folds back about 210 px out, leaving half the frame without an undistortion; this
        one reaches the frame corners about 74 degrees off the axis."""
        thesis = cls.thesis_default()
        D = np.array(
            [0.115493, 0.610741, -0.0035, 0.0015, 0.0371053, -0.0934049, 0.822691, 0.118324]
        )
        return cls(thesis.camera_matrix, D, (640, 480), name="thesis_whole_frame", model="rational")

    @classmethod
    def load(cls, path: str | Path) -> CameraCalibration:
        """Reads an OpenCV FileStorage file (YAML/XML/JSON) or a thesis-style YAML."""
        p = Path(path)
        src = str(p)
        try:
            text = read_text(p, MAX_FILE_BYTES)
        except FileInputError as exc:
            raise CalibrationError(f"calibration file {exc}") from None
        return _from_entries(_entries_of(text, src), src)

    @classmethod
    def builtin(cls, name: str) -> CameraCalibration:
        """A calibration shipped with cfvision, by name (`BUILTIN_CALIBRATIONS`)."""
        try:
            make = BUILTIN_CALIBRATIONS[name][0]
        except KeyError:
            raise CalibrationError(
                f"no built-in calibration {name!r}; one of {sorted(BUILTIN_CALIBRATIONS)}"
            ) from None
        return make()

    @classmethod
    def from_name_or_file(cls, value: str | Path) -> CameraCalibration:
        """A built-in calibration's name, or else a calibration file's path (a file that
        happens to share a built-in's name is read as ./NAME)."""
        if isinstance(value, str) and value in BUILTIN_CALIBRATIONS:
            return cls.builtin(value)
        return cls.load(value)

    def save(self, path: str | Path) -> None:
        """Writes an OpenCV FileStorage file; the format follows the extension (.yaml/.yml,
        .xml, .json), as `cv2.FileStorage` decides."""
        p = Path(path)
        if p.suffix.lower() not in (".yaml", ".yml", ".xml", ".json"):
            raise CalibrationError(
                f"calibration file {p}: extension must be .yaml, .yml, .xml or .json"
            )
        fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_WRITE)
        if not fs.isOpened():
            raise CalibrationError(f"calibration file {p}: cannot open for writing")
        try:
            fs.write("image_width", int(self.width))
            fs.write("image_height", int(self.height))
            fs.write("camera_matrix", np.ascontiguousarray(self.camera_matrix))
            fs.write("distortion_coefficients", self.dist_coeffs.reshape(1, -1).copy())
            if self.model != "brown5":
                fs.write("model", self.model)
            if self.name:
                fs.write("name", self.name)
        finally:
            fs.release()


# Calibrations shipped with cfvision: name -> (constructor, one-line description).
BUILTIN_CALIBRATIONS: dict[str, tuple[Callable[[], CameraCalibration], str]] = {
    "thesis": (
        CameraCalibration.thesis_default,
        "the thesis camera, 640x480 (section 5.1; the simulator's default lens)",
    ),
    "thesis_whole_frame": (
        CameraCalibration.thesis_whole_frame,
        "the thesis camera with a rational lens model fitted to it that is one-to-one over "
        "the whole frame",
    ),
}


@dataclass(frozen=True, eq=False)
class LensFile:
    """A calibration file of any of the three lens models (`vision.lens_models`): what
    `cfvision calibrate` writes, read back whole, for the models cfvision cannot fly with too."""

    model: str
    camera_matrix: F64
    dist_coeffs: F64  # as many as the model has: brown5 5, rational 8, fisheye 4
    image_size: tuple[int, int]
    source: str = ""

    def undistort(self, pixels: npt.ArrayLike) -> F64:
        """Undistorted normalised points (N, 2) of pixels (N, 2)."""
        return lens_models.undistort(self.model, self.camera_matrix, self.dist_coeffs, pixels)

    def project(self, points_C: npt.ArrayLike) -> F64:
        """Pixels (N, 2) of camera-frame points (N, 3)."""
        return lens_models.project(self.model, self.camera_matrix, self.dist_coeffs, points_C)

    def fold_radius(self) -> tuple[float, float]:
        """(r, r_d) normalised where the model stops being one-to-one ((inf, inf): never)."""
        return lens_models.fold_radius(self.model, self.dist_coeffs)

    def to_calibration(self, name: str = "") -> CameraCalibration:
        """The `CameraCalibration` of the file: a rational model whose terms beyond Brown's
        are zero is Brown's."""
        D, model = self.dist_coeffs, self.model
        if model == "rational" and not np.any(D[N_BROWN:] != 0.0):
            D, model = D[:N_BROWN], "brown5"
        try:
            return CameraCalibration(self.camera_matrix, D, self.image_size, name, model)
        except CalibrationError as exc:
            raise CalibrationError(f"calibration file {self.source}: {exc}") from None


def read_lens_file(path: str | Path) -> LensFile:
    """Reads a calibration file of any lens model (`LensFile`)."""
    p = Path(path)
    src = str(p)
    try:
        text = read_text(p, MAX_FILE_BYTES)
    except FileInputError as exc:
        raise CalibrationError(f"calibration file {exc}") from None
    entries = _entries_of(text, src)
    K, d_key, D = _matrix_and_coeffs(entries, src)
    model = _model_of(entries, src, D.size)
    want = lens_models.N_COEFFS[model]
    if model == "fisheye" and D.size != want:
        raise CalibrationError(
            f"calibration file {src}: key {d_key!r}: a fisheye model has {want} "
            f"coefficients, got {D.size}"
        )
    if D.size < want:
        D = np.concatenate([D, np.zeros(want - D.size)])
    if D.size > want and np.any(D[want:] != 0.0):
        raise CalibrationError(
            f"calibration file {src}: key {d_key!r}: the {model} model has {want} "
            f"coefficients; got non-zero terms beyond them {D[want:].tolist()}"
        )
    size = _size_from_entries(entries, src)
    _check_intrinsics(K, size, src)
    return LensFile(model, _readonly(K, (3, 3)), _readonly(D[:want], (want,)), size, src)


# --- parsing ------------------------------------------------------------------------------
def _entries_of(text: str, src: str) -> Mapping[str, Any]:
    try:
        return _parse(text, src)
    except RecursionError:  # the YAML, JSON and FileStorage readers recurse per level
        raise CalibrationError(f"calibration file {src}: nested too deeply") from None


def _model_of(entries: Mapping[str, Any], src: str, n_coeffs: int) -> str:
    found = _find(entries, MODEL_KEYS)
    if found is None:
        return "brown5" if n_coeffs <= N_BROWN else "rational"
    key, value = found
    if not isinstance(value, str):
        raise CalibrationError(f"calibration file {src}: key {key!r}: expected a model name")
    try:
        return lens_models.model_name(value)
    except ValueError as exc:
        raise CalibrationError(f"calibration file {src}: key {key!r}: {exc}") from None


def _raw_dist(value: Any, src: str, key: str) -> F64:
    return _dist_vector(_matrix_value(value, src, key), src, key)


def _dist_vector(D: F64, src: str, key: str) -> F64:
    """The coefficients as a flat vector of an accepted length, all finite."""
    if D.ndim > 2 or (D.ndim == 2 and 1 not in D.shape):
        raise CalibrationError(f"{src}: key {key!r}: expected a 1xN or Nx1 vector, got {D.shape}")
    D = D.reshape(-1)
    if D.size not in ACCEPTED_DIST_LENGTHS:
        raise CalibrationError(
            f"{src}: key {key!r}: expected {ACCEPTED_DIST_LENGTHS} coefficients, got {D.size}"
        )
    if not np.all(np.isfinite(D)):
        raise CalibrationError(f"{src}: key {key!r}: non-finite value in {D.tolist()}")
    return D


def _matrix_and_coeffs(entries: Mapping[str, Any], src: str) -> tuple[F64, str, F64]:
    found_k = _find(entries, CAMERA_MATRIX_KEYS)
    if found_k is None:
        raise CalibrationError(
            f"calibration file {src}: missing key camera_matrix (one of {list(CAMERA_MATRIX_KEYS)})"
        )
    found_d = _find(entries, DIST_COEFFS_KEYS)
    if found_d is None:
        raise CalibrationError(
            f"calibration file {src}: missing key distortion_coefficients "
            f"(one of {list(DIST_COEFFS_KEYS)})"
        )
    k_key, k_val = found_k
    d_key, d_val = found_d
    K = _as_matrix(_matrix_value(k_val, src, k_key), src, k_key)
    return K, d_key, _raw_dist(d_val, src, d_key)


def _parse(text: str, src: str) -> Mapping[str, Any]:
    head = text.lstrip()
    if head.startswith("%YAML") or head.startswith("<") or "!!opencv-matrix" in text:
        if not head.startswith(("%YAML", "<")):
            # Tagged OpenCV YAML missing its header: cv2 needs the header to parse it.
            text = "%YAML:1.0\n---\n" + text
        return _parse_filestorage(text, src)
    if head.startswith("{"):
        try:
            loaded: Any = json.loads(text)
        except json.JSONDecodeError as exc:
            raise CalibrationError(f"calibration file {src}: malformed JSON ({exc})") from None
    else:
        try:
            loaded = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            msg = " ".join(str(exc).split())
            raise CalibrationError(f"calibration file {src}: malformed YAML ({msg})") from None
    if not isinstance(loaded, Mapping):
        raise CalibrationError(
            f"calibration file {src}: expected a mapping of keys at the top level, "
            f"got {type(loaded).__name__}"
        )
    return loaded


def _parse_filestorage(text: str, src: str) -> Mapping[str, Any]:
    try:
        fs = cv2.FileStorage(text, cv2.FILE_STORAGE_READ | cv2.FILE_STORAGE_MEMORY)
    except (cv2.error, SystemError) as exc:
        # cv2 reports parse errors as cv2.error, wrapped in SystemError by the bindings.
        cause = exc.__cause__ if exc.__cause__ is not None else exc
        msg = " ".join(str(cause).split())
        raise CalibrationError(f"calibration file {src}: malformed OpenCV file ({msg})") from None
    try:
        if not fs.isOpened():
            raise CalibrationError(f"calibration file {src}: OpenCV cannot read it")
        root = fs.root()
        if not root.isMap():
            raise CalibrationError(f"calibration file {src}: expected a mapping of keys")
        return {key: _node_value(root.getNode(key), src, key) for key in list(root.keys())}
    finally:
        fs.release()


def _node_value(node: cv2.FileNode, src: str, key: str) -> Any:
    """A FileNode as plain Python: matrices as arrays, maps as dicts, sequences as lists."""
    try:
        if node.isMap():
            keys = tuple(node.keys())
            if {"rows", "cols", "data"} <= set(keys):
                return node.mat()
            return {k: _node_value(node.getNode(k), src, f"{key}.{k}") for k in keys}
        if node.isSeq():
            return [_node_value(node.at(i), src, f"{key}[{i}]") for i in range(node.size())]
        if node.isInt() or node.isReal():
            return node.real()
        if node.isString():
            return node.string()
        return None
    except (cv2.error, SystemError) as exc:
        raise CalibrationError(
            f"calibration file {src}: key {key!r}: unreadable OpenCV node ({exc})"
        ) from None


def _find(entries: Mapping[str, Any], keys: tuple[str, ...]) -> tuple[str, Any] | None:
    for key in keys:
        if key in entries and entries[key] is not None:
            return key, entries[key]
    return None


def _matrix_value(value: Any, src: str, key: str) -> F64:
    """Array from nested lists, a flat list, a numpy array or a {rows, cols, data} mapping."""
    if isinstance(value, Mapping):
        if "data" not in value:
            raise CalibrationError(f"calibration file {src}: key {key!r}: mapping without 'data'")
        arr = _matrix_value(value["data"], src, key)
        if "rows" in value and "cols" in value:
            try:
                rows, cols = int(value["rows"]), int(value["cols"])
            except (TypeError, ValueError):
                raise CalibrationError(
                    f"calibration file {src}: key {key!r}: rows/cols must be integers"
                ) from None
            if arr.size != rows * cols:
                raise CalibrationError(
                    f"calibration file {src}: key {key!r}: {arr.size} values for {rows}x{cols}"
                )
            arr = arr.reshape(rows, cols)
        return arr
    if isinstance(value, str | bytes | bool):
        raise CalibrationError(
            f"calibration file {src}: key {key!r}: expected numbers, got {value!r}"
        )
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(
            f"calibration file {src}: key {key!r}: expected a matrix of numbers, got {value!r}"
        ) from None
    return arr


def _from_entries(entries: Mapping[str, Any], src: str) -> CameraCalibration:
    K, d_key, raw = _matrix_and_coeffs(entries, src)
    model = _model_of(entries, src, raw.size)
    D = _as_dist(raw, src, d_key, model)
    if model == "rational" and not np.any(D[N_BROWN:] != 0.0):
        D, model = D[:N_BROWN], "brown5"  # the rational model without its extra terms
    size = _size_from_entries(entries, src)
    name_val = entries.get("name", "")
    name = name_val if isinstance(name_val, str) else ""
    _check_intrinsics(K, size, src)  # here, so the message names the file
    return CameraCalibration(K, D, size, name=name, model=model)


def _size_from_entries(entries: Mapping[str, Any], src: str) -> tuple[int, int]:
    w = _find(entries, IMAGE_WIDTH_KEYS)
    h = _find(entries, IMAGE_HEIGHT_KEYS)
    if w is not None and h is not None:
        return (_as_int(w[1], src, w[0]), _as_int(h[1], src, h[0]))
    if w is not None or h is not None:
        raise CalibrationError(
            f"calibration file {src}: key image_width/image_height: only one of them given"
        )
    both = _find(entries, IMAGE_SIZE_KEYS)
    if both is not None:
        arr = _matrix_value(both[1], src, both[0]).reshape(-1)
        if arr.size != 2:
            raise CalibrationError(
                f"calibration file {src}: key {both[0]!r}: expected [width, height], "
                f"got {arr.size} values"
            )
        return (_as_int(arr[0], src, both[0]), _as_int(arr[1], src, both[0]))
    # The thesis-style file has no size: it is the thesis camera's 640x480.
    return DEFAULT_IMAGE_SIZE


# --- validation ---------------------------------------------------------------------------
def _as_int(value: Any, src: str, key: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise CalibrationError(f"calibration file {src}: key {key!r}: expected an integer")
    f = float(value)
    if not math.isfinite(f) or f != int(f) or not (0 < f <= MAX_IMAGE_SIDE_PX):
        raise CalibrationError(
            f"calibration file {src}: key {key!r}: expected a positive integer "
            f"<= {MAX_IMAGE_SIDE_PX}, got {value!r}"
        )
    return int(f)


def _as_size(size: Any, src: str) -> tuple[int, int]:
    try:
        w, h = size
    except (TypeError, ValueError):
        raise CalibrationError(
            f"{src}: image_size: expected (width, height), got {size!r}"
        ) from None
    return (_as_int(w, src, "image_width"), _as_int(h, src, "image_height"))


def _as_matrix(value: Any, src: str, key: str) -> F64:
    try:
        K = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{src}: key {key!r}: expected a 3x3 matrix of numbers") from None
    if K.shape != (3, 3):
        if K.size == 9 and K.ndim <= 2:
            K = K.reshape(3, 3)  # a flat list of 9, as ROS writes K
        else:
            raise CalibrationError(f"{src}: key {key!r}: expected a 3x3 matrix, got {K.shape}")
    if not np.all(np.isfinite(K)):
        raise CalibrationError(f"{src}: key {key!r}: non-finite value in {K.tolist()}")
    return K


def _as_dist(value: Any, src: str, key: str, model: str = "brown5") -> F64:
    """The coefficients of `model`, as many as it has (`lens_models.N_COEFFS`)."""
    try:
        D = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{src}: key {key!r}: expected a vector of numbers") from None
    D = _dist_vector(D, src, key)
    want = lens_models.N_COEFFS[model]
    if model == "fisheye" and D.size != want:
        raise CalibrationError(
            f"{src}: key {key!r}: a fisheye model has {want} coefficients (k1 k2 k3 k4), "
            f"got {D.size}"
        )
    if D.size > want and np.any(D[want:] != 0.0):
        names = {"brown5": "5-coefficient Brown (k1 k2 p1 p2 k3)", "rational": "rational"}
        raise CalibrationError(
            f"{src}: key {key!r}: the {names[model]} model has {want} coefficients; got "
            f"non-zero higher terms {D[want:].tolist()}"
            + (" (8 coefficients are the rational model)" if model == "brown5" else "")
        )
    if D.size < want:
        D = np.concatenate([D, np.zeros(want - D.size)])
    return D[:want]


def _check_intrinsics(K: F64, size: tuple[int, int], src: str) -> None:
    key = "camera_matrix"
    if not (K[0, 0] > 0.0 and K[1, 1] > 0.0):
        raise CalibrationError(
            f"{src}: key {key!r}: focal lengths must be positive, got fx={K[0, 0]} fy={K[1, 1]}"
        )
    if K[1, 0] != 0.0 or K[2, 0] != 0.0 or K[2, 1] != 0.0 or K[2, 2] != 1.0:
        raise CalibrationError(
            f"{src}: key {key!r}: expected the form [[fx, s, cx], [0, fy, cy], [0, 0, 1]], "
            f"got {K.tolist()}"
        )
    w, h = size
    if not (0.0 < K[0, 2] < w and 0.0 < K[1, 2] < h):
        raise CalibrationError(
            f"{src}: key {key!r}: principal point ({K[0, 2]}, {K[1, 2]}) outside the {w}x{h} image"
        )
