"""The simulated camera's renderer: the scene of `sim.camera.scene`, seen through a
calibrated lens, as 8-bit gray frames. It puts three parts together, one module each:

- `lens`: the calibration's camera model, continued where its polynomial folds back, and the
  rays of the pixel grid (inverted once per renderer);
- `surfaces`: what is drawn, as radiance: the room traced on a coarse grid, the stand's
  board with the marker (supersampled) and its post as textured planes;
- `effects`: what the optics, sensor and video link add (blur, motion blur, glare, exposure,
  noise, contrast, interference lines, the 8-bit quantisation) and the analog link's
  artefacts (`sim.camera.analog`) when `Effects.analog` turns them on.

Here: where the stand is (its place in the scene plus a `MarkerOffset`), the true corners, and
the marker views the vision tests and benchmarks render (`render_marker_view`).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import numpy.typing as npt

from cfvision.frames import R_M_O, R_M_O_FLOOR, rot_x, rot_y, rot_z
from cfvision.sim.camera.effects import (
    NO_EFFECTS,
    CameraMotion,
    Effects,
    ImageEffects,
    image_velocity,
)
from cfvision.sim.camera.lens import LensModel, corners_in_view
from cfvision.sim.camera.scene import MarkerSpec, PlacedMarker, Scene
from cfvision.sim.camera.surfaces import Surfaces
from cfvision.sim.stand import StandOffset
from cfvision.vision.calibration import CameraCalibration

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
U8 = npt.NDArray[np.uint8]


# The stand moved from its place (its path, the `marker_moved` fault): `sim.stand` says where.
MarkerOffset = StandOffset


class Renderer:
    """Renders 8-bit gray frames of `scene` through `calibration` (thesis default)."""

    def __init__(
        self,
        calibration: CameraCalibration | None = None,
        scene: Scene | None = None,
        seed: int = 0,
        backend: str = "rust",
    ) -> None:
        """`backend` draws the pixels: "rust" (the core's kernels) or "python" (its numpy and
        OpenCV twin); both draw the same frames to float rounding."""
        self.calibration = calibration or CameraCalibration.default()
        self.scene = scene or Scene()
        self.lens = LensModel(self.calibration, backend)
        self.width, self.height = self.calibration.image_size
        self.surfaces = Surfaces(self.calibration, self.scene, self.lens, backend)
        self.image_effects = ImageEffects(self.lens, seed, backend)

    # --- geometry ------------------------------------------------------------------------
    def marker_pose_W(self, offset: MarkerOffset | None = None) -> tuple[F64, F64]:
        """(R_W_O, p_W_O): the marker object frame in the world."""
        o = offset or MarkerOffset()
        # On the floor, W's axes are the floor marker's M (frames.R_M_O_FLOOR).
        R_W_M_O = R_M_O_FLOOR if self.scene.marker_on_floor else R_M_O
        R_W_O = rot_z(math.radians(o.dyaw_deg)) @ R_W_M_O
        p_W_O = self.scene.marker_center_W + np.array([o.dx_m, o.dy_m, o.dz_m])
        return R_W_O, p_W_O

    def marker_in_camera(
        self, R_W_C: F64, p_W_C: F64, offset: MarkerOffset | None = None
    ) -> tuple[F64, F64]:
        """(R_C_O, t_C_O), the true marker pose (frames.marker_in_camera, plus any offset)."""
        R_W_O, p_W_O = self.marker_pose_W(offset)
        R_C_W = np.asarray(R_W_C, dtype=np.float64).T
        return R_C_W @ R_W_O, R_C_W @ (p_W_O - np.asarray(p_W_C, dtype=np.float64))

    def true_corners(
        self, R_W_C: F64, p_W_C: F64, offset: MarkerOffset | None = None
    ) -> tuple[F64, bool]:
        """The marker's outer corners in pixels (4, 2), OpenCV order, and whether all four
        are in front of the camera, inside the image and where the lens model is exact."""
        R_C_O, t_C_O = self.marker_in_camera(R_W_C, p_W_C, offset)
        scene = self.scene
        return corners_in_view(self.lens, scene.marker, R_C_O, t_C_O, scene.marker_corners_O())

    def marker_poses_W(self, offset: MarkerOffset | None = None) -> dict[int, tuple[F64, F64]]:
        """(R_W_O, p_W_O) of every marker by id: the main one (with `offset`) and the scene's
        further markers (`Scene.extra_markers`)."""
        out = {self.scene.marker.marker_id: self.marker_pose_W(offset)}
        for placed in self.scene.extra_markers:
            out[placed.marker.marker_id] = _placed_pose_W(placed)
        return out

    def all_true_corners(
        self, R_W_C: F64, p_W_C: F64, offset: MarkerOffset | None = None
    ) -> dict[int, tuple[F64, bool]]:
        """`true_corners` of every marker by id (ground truth for a map of markers); a board
        nearer the camera may hide a marker that is still reported in view."""
        out = {self.scene.marker.marker_id: self.true_corners(R_W_C, p_W_C, offset)}
        R_C_W = np.asarray(R_W_C, dtype=np.float64).T
        p = np.asarray(p_W_C, dtype=np.float64)
        for placed in self.scene.extra_markers:
            R_W_O, p_W_O = _placed_pose_W(placed)
            out[placed.marker.marker_id] = corners_in_view(
                self.lens, placed.marker, R_C_W @ R_W_O, R_C_W @ (p_W_O - p)
            )
        return out

    def _extra_poses(self, R_W_C: F64, p_W_C: F64) -> list[tuple[F64, F64]]:
        R_C_W = R_W_C.T
        poses = []
        for placed in self.scene.extra_markers:
            R_W_O, p_W_O = _placed_pose_W(placed)
            poses.append((R_C_W @ R_W_O, R_C_W @ (p_W_O - p_W_C)))
        return poses

    # --- rendering -----------------------------------------------------------------------
    def render_linear(
        self,
        R_W_C: F64,
        p_W_C: F64,
        marker_offset: MarkerOffset | None = None,
        occlusion_fraction: float = 0.0,
    ) -> F32:
        """The scene's radiance at each pixel (0..1 of the white level), no effects."""
        R_W_C = np.asarray(R_W_C, dtype=np.float64)
        p_W_C = np.asarray(p_W_C, dtype=np.float64)
        R_C_O, t_C_O = self.marker_in_camera(R_W_C, p_W_C, marker_offset)
        _, p_W_O = self.marker_pose_W(marker_offset)
        floor_Y = -float(p_W_O[2])
        return self.surfaces.radiance(
            R_W_C, p_W_C, R_C_O, t_C_O, floor_Y, occlusion_fraction,
            self._extra_poses(R_W_C, p_W_C),
        )  # fmt: skip

    def render(
        self,
        R_W_C: F64,
        p_W_C: F64,
        effects: Effects | None = None,
        motion: CameraMotion | None = None,
        marker_offset: MarkerOffset | None = None,
        occlusion_fraction: float = 0.0,
    ) -> U8:
        """One 8-bit gray frame (height, width) from the camera pose (R_W_C, p_W_C)."""
        fx = effects or NO_EFFECTS
        radiance = self.render_linear(R_W_C, p_W_C, marker_offset, occlusion_fraction)
        _, p_W_O = self.marker_pose_W(marker_offset)
        return self.image_effects.apply(radiance, fx, R_W_C, p_W_C, p_W_O, motion)

    def image_velocity(
        self,
        R_W_C: F64,
        p_W_C: F64,
        motion: CameraMotion,
        offset: MarkerOffset | None = None,
    ) -> tuple[float, float]:
        """Pixels per second of the marker centre's image (a point 2 m ahead when the marker
        is not in front) under `motion`, by a central difference over +-1 ms."""
        _, p_W_O = self.marker_pose_W(offset)
        return image_velocity(self.lens, R_W_C, p_W_C, p_W_O, motion)


def _placed_pose_W(placed: PlacedMarker) -> tuple[F64, F64]:
    """(R_W_O, p_W_O) of a further marker: the main marker's axes turned about z."""
    return rot_z(math.radians(placed.yaw_deg)) @ R_M_O, placed.center_W


# --- marker views for vision tests ----------------------------------------------------------
def marker_pose_facing(
    distance_m: float,
    yaw_deg: float = 0.0,
    pitch_deg: float = 0.0,
    roll_deg: float = 0.0,
    offset_C_m: tuple[float, float] = (0.0, 0.0),
) -> tuple[F64, F64]:
    """(R_C_O, t_C_O) of a marker `distance_m` in front of the camera, facing it, turned by
    `yaw_deg` about its own vertical axis (the tilt of thesis Table 5.3), `pitch_deg` about
    its horizontal axis and `roll_deg` in its plane, shifted by `offset_C_m` (x right, y down)."""
    facing = np.diag([1.0, -1.0, -1.0])  # O's z toward the camera, O's y up
    R_C_O = (
        facing
        @ rot_y(math.radians(yaw_deg))
        @ rot_x(math.radians(pitch_deg))
        @ rot_z(math.radians(roll_deg))
    )
    return R_C_O, np.array([offset_C_m[0], offset_C_m[1], distance_m], dtype=np.float64)


@functools.lru_cache(maxsize=8)
def _cached_renderer(calibration: CameraCalibration, scene: Scene, seed: int) -> Renderer:
    return Renderer(calibration, scene, seed)


def render_marker_view(
    R_C_O: F64,
    t_C_O: F64,
    calibration: CameraCalibration | None = None,
    marker: MarkerSpec | None = None,
    effects: Effects | None = None,
    seed: int = 0,
    occlusion_fraction: float = 0.0,
    scene: Scene | None = None,
    motion: CameraMotion | None = None,
) -> tuple[U8, F64]:
    """A frame showing the marker at pose (R_C_O, t_C_O) in the camera frame (the rest of
    the scene around it), and the true corner pixels (4, 2) in OpenCV order.

    The renderer for (calibration, scene, seed) is cached, so sweeps are cheap; its noise
    generator carries on between calls. `motion` is the camera's (world frame), for motion
    blur and the analog link's rolling shutter and interlacing."""
    calibration = calibration or CameraCalibration.default()
    if scene is None:
        scene = Scene(marker=marker or MarkerSpec())
    elif marker is not None and marker != scene.marker:
        raise ValueError("marker: given both a scene and a different marker")
    renderer = _cached_renderer(calibration, scene, seed)
    R_C_O = np.asarray(R_C_O, dtype=np.float64)
    t_C_O = np.asarray(t_C_O, dtype=np.float64).reshape(3)
    R_W_O, p_W_O = renderer.marker_pose_W()
    R_W_C = R_W_O @ R_C_O.T
    p_W_C = p_W_O - R_W_C @ t_C_O
    image = renderer.render(
        R_W_C, p_W_C, effects=effects, motion=motion, occlusion_fraction=occlusion_fraction
    )
    corners, _ = corners_in_view(
        renderer.lens, scene.marker, R_C_O, t_C_O, scene.marker_corners_O()
    )
    return image, corners
