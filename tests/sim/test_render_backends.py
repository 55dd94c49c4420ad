"""The renderer's two backends draw the same frames: the Rust kernels (`_cfcore.trace_room`,
`blend_plane`, `quantize_frame`) against their numpy/OpenCV twin, and both refuse bad
arguments the same way, naming the argument."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cfvision.core import load_backend
from cfvision.sim.camera.effects import CameraMotion, Effects
from cfvision.sim.camera.render import Renderer, marker_pose_facing
from cfvision.sim.camera.scene import MarkerSpec, PlacedMarker, Scene
from cfvision.sim.stand import StandOffset

# Radiance is 0..1: the backends differ by float rounding (reciprocals for divisions,
# summation order), a few 1e-5 where a texel edge meets a sample.
MAX_RADIANCE_DIFF = 2e-4
MEAN_RADIANCE_DIFF = 1e-6
# After the 8-bit rounding: one gray level, on a handful of pixels of the 307200.
MAX_PIXELS_DIFFERING = 200

POSES = [
    # (distance m, yaw, pitch, roll deg, lateral offset m)
    (0.3, 5.0, 0.0, 0.0, (0.0, 0.0)),  # the board fills much of the frame
    (1.0, 30.0, 10.0, 5.0, (0.05, -0.03)),
    (2.5, -45.0, -5.0, 20.0, (-0.2, 0.1)),
    (4.0, 10.0, 0.0, 0.0, (0.4, 0.2)),  # the marker small, near the image's edge
    (1.2, 170.0, 0.0, 0.0, (0.0, 0.0)),  # the board's plain back
]


def _camera_pose(r: Renderer, pose: tuple) -> tuple[np.ndarray, np.ndarray]:
    d, yaw, pitch, roll, off = pose
    R_C_O, t_C_O = marker_pose_facing(d, yaw, pitch, roll, off)
    R_W_O, p_W_O = r.marker_pose_W()
    R_W_C = R_W_O @ R_C_O.T
    return R_W_C, p_W_O - R_W_C @ t_C_O


def _pair(scene: Scene | None = None, seed: int = 3) -> tuple[Renderer, Renderer]:
    return Renderer(scene=scene, seed=seed, backend="rust"), Renderer(
        scene=scene, seed=seed, backend="python"
    )


@pytest.mark.parametrize("pose", POSES)
def test_radiance_is_the_same_in_both_backends(pose: tuple) -> None:
    rust, python = _pair()
    R_W_C, p_W_C = _camera_pose(rust, pose)
    a = rust.render_linear(R_W_C, p_W_C)
    b = python.render_linear(R_W_C, p_W_C)
    diff = np.abs(a.astype(np.float64) - b)
    assert diff.max() < MAX_RADIANCE_DIFF
    assert diff.mean() < MEAN_RADIANCE_DIFF
    # and it is a scene, not an empty frame: board white and marker black both present
    assert a.max() > 0.85 and a.min() < 0.2


def test_occlusion_moved_stand_and_further_markers_match() -> None:
    further = PlacedMarker(MarkerSpec(marker_id=7), x_m=1.6, y_m=0.3, height_m=0.3, yaw_deg=15.0)
    scene = Scene(extra_markers=(further,))
    rust, python = _pair(scene)
    R_W_C, p_W_C = _camera_pose(rust, (1.4, 10.0, 0.0, 0.0, (0.1, 0.0)))
    offset = StandOffset(dx_m=0.05, dz_m=-0.1, dyaw_deg=8.0)
    a = rust.render_linear(R_W_C, p_W_C, offset, occlusion_fraction=0.4)
    b = python.render_linear(R_W_C, p_W_C, offset, occlusion_fraction=0.4)
    assert np.abs(a - b).max() < MAX_RADIANCE_DIFF
    # the occluding sheet is drawn: the frame differs from the unoccluded one
    clear = rust.render_linear(R_W_C, p_W_C, offset)
    assert np.abs(a - clear).max() > 0.1


def test_frames_with_noise_and_motion_blur_match() -> None:
    fx = Effects(noise_sigma=2.0, exposure_time_s=0.005)
    motion = CameraMotion(v_W_mps=(0.3, 0.1, 0.0), omega_W_radps=(0.0, 0.0, 0.5))
    rust, python = _pair(seed=11)
    for pose in POSES[:3]:
        R_W_C, p_W_C = _camera_pose(rust, pose)
        a = rust.render(R_W_C, p_W_C, effects=fx, motion=motion)
        b = python.render(R_W_C, p_W_C, effects=fx, motion=motion)
        assert a.dtype == b.dtype == np.uint8
        diff = np.abs(a.astype(int) - b)
        assert diff.max() <= 1
        assert np.count_nonzero(diff) <= MAX_PIXELS_DIFFERING
    # the noise is really there (same draws in both): two exposures of one pose differ
    again = rust.render(R_W_C, p_W_C, effects=fx, motion=motion)
    assert np.count_nonzero(again != a) > 1000


@pytest.mark.parametrize("backend", ["rust", "python"])
def test_quantize_frame_rounds_clamps_and_adds_the_noise(backend: str) -> None:
    core = load_backend(backend)
    radiance = np.array([[0.0, 0.5, 1.0, 2.0, -1.0]], np.float32)
    assert core.quantize_frame(radiance, 255.0).tolist() == [[0, 128, 255, 255, 0]]
    noise = np.array([[1.0, -1.0, 0.0, 0.0, 0.0]], np.float32)
    out = core.quantize_frame(radiance, 255.0, noise, 2.0)
    assert out[0, :2].tolist() == [2, 126]  # 0 + 2 + 0.5; 127.5 - 2 + 0.5


def _kernel_args() -> dict[str, object]:
    r = Renderer()
    s = r.surfaces
    return {
        "image": np.zeros((480, 640), np.float32),
        "rays": np.ascontiguousarray(s._rays),
        "texture": s._board.levels[2],
        "homography": np.diag([100.0, 100.0, 1.0]),
        "coarse": np.ascontiguousarray(s._coarse_rays),
        "atlas": s._atlas.image,
        "room": s._room,
        "rows": s._face_rows,
    }


@pytest.mark.parametrize("backend", ["rust", "python"])
def test_kernels_refuse_bad_arguments_naming_them(backend: str) -> None:
    core = load_backend(backend)
    k = _kernel_args()
    image, rays, tex, H = k["image"], k["rays"], k["texture"], k["homography"]

    def blend(**change: object) -> None:
        args = {"image": image, "rays": rays, "box_px": (10, 10, 50, 50), "homography": H,
                "texture": tex, "supersample": 2}  # fmt: skip
        args.update(change)
        core.blend_plane(**args)

    with pytest.raises(TypeError, match=r"^image: expected dtype float32"):
        blend(image=image.astype(np.float64))
    with pytest.raises(ValueError, match=r"^rays: expected one ray per pixel"):
        blend(rays=np.ascontiguousarray(rays[:100]))
    with pytest.raises(ValueError, match=r"^box_px"):
        blend(box_px=(10, 10, 700, 50))
    with pytest.raises(ValueError, match=r"^box_px"):
        blend(box_px=(50, 10, 10, 50))
    with pytest.raises(ValueError, match=r"^supersample"):
        blend(supersample=9)
    with pytest.raises(ValueError, match=r"^homography: must be finite"):
        blend(homography=np.full((3, 3), math.nan))
    with pytest.raises(ValueError, match=r"^texture: expected shape"):
        blend(texture=np.zeros((8, 8), np.float32))
    with pytest.raises(ValueError, match=r"^image: must be C-contiguous"):
        blend(image=np.zeros((640, 480), np.float32).T)
    bad_rays = rays.copy()
    bad_rays[20, 20] = math.nan
    with pytest.raises(ValueError, match=r"^rays: not finite"):
        blend(rays=bad_rays)
    with pytest.raises(ValueError, match=r"^v_max: must be finite"):
        blend(v_max=math.inf)
    R, p = np.eye(3), np.array([0.5, 0.0, 1.0])
    coarse, atlas, room, rows = k["coarse"], k["atlas"], k["room"], k["rows"]
    with pytest.raises(ValueError, match=r"^room\[0\]: must be finite"):
        core.trace_room(coarse, R, p, atlas, (math.nan, *room[1:]), rows, (640, 480))
    with pytest.raises(ValueError, match=r"^room: expected back_x < front_x"):
        core.trace_room(coarse, R, p, atlas, (5.0, *room[1:]), rows, (640, 480))
    with pytest.raises(ValueError, match=r"^out_size\[0\]"):
        core.trace_room(coarse, R, p, atlas, room, rows, (0, 480))
    with pytest.raises(ValueError, match=r"^out_size: 65536 x 65536 is above the limit"):
        core.trace_room(coarse, R, p, atlas, room, rows, (65536, 65536))
    with pytest.raises(ValueError, match=r"^p_W_C: expected shape"):
        core.trace_room(coarse, R, np.zeros(2), atlas, room, rows, (640, 480))
    with pytest.raises(ValueError, match=r"^noise: expected shape"):
        core.quantize_frame(image, 255.0, np.zeros((4, 4), np.float32), 1.0)
    # a blend into a box leaves the pixels outside it alone
    out = np.full((480, 640), 0.25, np.float32)
    onto = np.array([[200.0, 0.0, 30.0], [0.0, 200.0, 30.0], [0.0, 0.0, 1.0]])
    core.blend_plane(out, rays, (300, 200, 340, 240), onto, tex, 2)
    assert np.all(out[:200] == 0.25) and np.all(out[:, :300] == 0.25)
    assert np.any(out[200:240, 300:340] != 0.25)


def test_the_bowed_sheet_coordinates_are_the_same_to_the_bit() -> None:
    """The bowed sheet's texture coordinates: the Rust core does the numpy twin's double
    arithmetic operation for operation (its AVX2 lanes too), so a bowed board renders the
    same frames in both, to the bit; bad arguments are refused by name in both."""
    rng = np.random.default_rng(11)
    rays = np.ascontiguousarray(rng.uniform(-0.9, 0.9, (120, 160, 2)).astype(np.float32))
    rays[7, 9] = (math.nan, 0.2)
    H = np.array([[300.0, 2.0, 150.0], [-1.0, -300.0, 150.0], [0.01, 0.02, 1.0]])
    rust, twin = load_backend("rust"), load_backend("python")
    for k in range(12):
        c, s = math.cos(0.3 * k), math.sin(0.3 * k)
        R = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])  # turned about O's y
        p = np.array([0.2 * s, -0.05, 0.3 + 0.2 * k - 1.0])  # behind the plane too
        box = (k, 2 * k, 160 - 3 * k, 120 - k)  # widths that are no multiple of four
        a = rust.bowed_plane_uv(rays, box, R, p, 0.004, 0.12, k % 6, H)
        with np.errstate(all="ignore"):
            b = twin.bowed_plane_uv(rays, box, R, p, 0.004, 0.12, k % 6, H)
        assert a.dtype == b.dtype == np.float32
        assert a.shape == b.shape == (box[3] - box[1], box[2] - box[0], 2)
        assert np.array_equal(a, b, equal_nan=True)
    for core in (rust, twin):
        with pytest.raises(ValueError, match=r"^half_width_m"):
            core.bowed_plane_uv(rays, (0, 0, 4, 4), np.eye(3), np.ones(3), 0.004, 0.0, 4, H)
        with pytest.raises(ValueError, match=r"^box_px"):
            core.bowed_plane_uv(rays, (0, 0, 400, 4), np.eye(3), np.ones(3), 0.004, 0.1, 4, H)
        with pytest.raises(ValueError, match=r"^steps"):
            core.bowed_plane_uv(rays, (0, 0, 4, 4), np.eye(3), np.ones(3), 0.004, 0.1, 99, H)
        with pytest.raises(TypeError, match=r"^rays"):
            core.bowed_plane_uv(rays.astype(np.float64), (0, 0, 4, 4), np.eye(3), np.ones(3),
                                0.004, 0.1, 4, H)  # fmt: skip
