"""Fuzz tests of every public function and method of the core, Rust and twin side by side.

Each case draws valid arguments and, most of the time, replaces one of them with something
hostile (a wrong type or dtype, a wrong shape, NaN, inf, 1e308, an int beyond 64 bits...).
Both backends get the same call; the test asserts that
- only TypeError, ValueError or MemoryError escape (never ZeroDivisionError, OverflowError,
  LinAlgError, a pyo3 PanicException, a warning turned error...), and each message starts with
  the name of one of the call's arguments;
- both backends accept or refuse the same inputs (the same exception type), and where they
  accept, their results (and the state of an object after each method call) agree within a
  tolerance.
The number of examples is bounded by the "core-fuzz" settings profile (override with
CFVISION_FUZZ_EXAMPLES) so that the file stays well under a minute on a busy 2-core machine.
"""

from __future__ import annotations

import contextlib
import copy
import inspect
import math
import os
from collections.abc import Callable, Sequence
from types import ModuleType, SimpleNamespace
from typing import Any

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from cfvision import _cfcore
from cfvision.core import load_backend
from cfvision.core.frame import FrameCoreConfig

RUST = load_backend("rust")
TWIN = load_backend("python")

settings.register_profile(
    "core-fuzz",
    max_examples=int(os.environ.get("CFVISION_FUZZ_EXAMPLES", "40")),
    deadline=None,
    database=None,
    suppress_health_check=list(HealthCheck),
)
FUZZ = settings(settings.get_profile("core-fuzz"))

Call = tuple[tuple[Any, ...], dict[str, Any]]

# --- hostile values --------------------------------------------------------------------------
EXTREME_FLOATS = [
    math.nan,
    math.inf,
    -math.inf,
    1e308,
    -1e308,
    1e-308,
    5e-324,
    0.0,
    -0.0,
    1e154,
    -1e200,
]
WRONG_SCALARS: list[object] = [
    "1.5",
    b"1",
    [1.0],
    (1.0,),
    np.array(1.0),
    np.array([1.0]),
    object(),
    10**400,
    -(10**400),
    1j,
    np.float32(0.25),
    np.int64(3),
    True,
    None,
]
WRONG_INTS: list[object] = [
    True,
    1.0,
    "3",
    2**70,
    -(2**70),
    -1,
    np.int64(2),
    np.uint64(2**64 - 1),
    np.float64(2.0),
    None,
    0,
    2**32,
    np.bool_(True),
]
WRONG_BOOLS: list[object] = [1, 0, "yes", None, np.bool_(False), np.float64(1.0), [True]]


def weird_real() -> st.SearchStrategy[object]:
    return st.one_of(
        st.sampled_from(EXTREME_FLOATS),
        st.sampled_from(WRONG_SCALARS),
        st.floats(allow_nan=True, allow_infinity=True),
    )


def weird_array(shape: Sequence[int]) -> st.SearchStrategy[object]:
    """Something other than a finite float64 array of `shape`."""
    shape = tuple(shape)

    def variants(base: np.ndarray) -> list[object]:
        bad_shape = (*shape, 1) if shape else (1,)
        out: list[object] = [
            base.astype(np.float32),
            base.astype(np.int64),
            base.astype(object),
            base.tolist(),
            np.zeros(bad_shape),
            np.zeros((*shape[::-1], 2)) if shape else np.zeros(2),
            np.array(1.0),
            "abc",
            None,
            np.zeros((0, *shape[1:])),
            np.full(shape, 1e308),
            np.full(shape, -1e308),
            np.full(shape, 1e-308),
            np.repeat(base, 2, axis=0)[::2] if shape else base,
        ]
        for bad in (math.nan, math.inf, -math.inf):
            b = base.copy()
            if b.size:
                b.flat[b.size // 2] = bad
            out.append(b)
        return out

    return st.builds(lambda: np.ones(shape)).flatmap(lambda base: st.sampled_from(variants(base)))


def floats(lo: float, hi: float) -> st.SearchStrategy[float]:
    return st.floats(lo, hi, allow_nan=False, allow_infinity=False)


def arrays(shape: Sequence[int], lo: float, hi: float) -> st.SearchStrategy[np.ndarray]:
    n = int(np.prod(shape))
    return st.lists(floats(lo, hi), min_size=n, max_size=n).map(
        lambda v: np.array(v, dtype=np.float64).reshape(shape)
    )


@st.composite
def mutated(draw: st.DrawFn, valid: Call, kinds: dict[str, st.SearchStrategy[object]]) -> Call:
    """`valid` with, most of the time, one argument replaced by a hostile value."""
    args, kwargs = list(valid[0]), dict(valid[1])
    # Half the calls are valid, so that results get compared too.
    choice = draw(st.integers(0, len(kinds) - 1)) if draw(st.booleans()) else -1
    if choice >= 0:
        name = sorted(kinds)[choice]
        value = draw(kinds[name])
        if isinstance(name, str) and name.startswith("#"):
            args[int(name[1:])] = value
        else:
            kwargs[name] = value
    return tuple(args), kwargs


# --- valid values ------------------------------------------------------------------------------
@st.composite
def cameras(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    fx = draw(floats(100.0, 800.0))
    fy = fx * draw(floats(0.9, 1.1))
    skew = draw(st.sampled_from([0.0, 0.0, draw(floats(-1.0, 1.0))]))
    K = np.array([[fx, skew, draw(floats(200.0, 400.0))], [0.0, fy, draw(floats(150.0, 300.0))]])
    K = np.vstack([K, [0.0, 0.0, 1.0]])
    dist = draw(
        st.sampled_from(
            [
                np.zeros(5),
                np.array([-0.05, 0.01, 0.0, 0.0, 0.0]),
                np.array([0.1, -0.02, 0.001, -0.001, 0.0]),
            ]
        )
    )
    return K, dist.copy()


@st.composite
def quads(draw: st.DrawFn, K: np.ndarray) -> np.ndarray:
    """Corners (4, 2) of a roughly square marker near the principal point, OpenCV order."""
    cx, cy = K[0, 2] + draw(floats(-60.0, 60.0)), K[1, 2] + draw(floats(-60.0, 60.0))
    half = draw(floats(5.0, 60.0))
    angle = draw(floats(-0.5, 0.5))
    c, s = math.cos(angle), math.sin(angle)
    square = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
    rot = square @ np.array([[c, s], [-s, c]])
    jitter = np.array(draw(arrays((4, 2), -0.2, 0.2))) * half
    return np.asarray(rot + jitter + [cx, cy], dtype=np.float64)


def rotation(rvec: Sequence[float]) -> np.ndarray:
    R, _ = cv2.Rodrigues(np.asarray(rvec, dtype=np.float64))
    return np.asarray(R, dtype=np.float64)


# --- comparing results -------------------------------------------------------------------------
RTOL, ATOL = 1e-6, 1e-9

RESULT_PROPERTIES = {
    "PoseSolution": ["rvec", "tvec", "rotation", "reprojection_error_px"],
    "UpdateResult": ["accepted", "forced", "nis"],
    "RefineResult": ["corners", "ok", "edge_rms_px", "edge_points", "method", "reason"],
    "FrameOutput": [
        "has_measurement",
        "accepted",
        "forced",
        "nis",
        "ambiguous",
        "reprojection_error_px",
        "markers_used",
        "measured",
        "state",
        "vx_marker_mps",
        "vy_marker_mps",
        "vx_body_mps",
        "vy_body_mps",
        "yaw_rate_rad_s",
        "pid",
        "lost",
        "pose_error",
    ],
}
STATE_PROPERTIES = {
    "PoseKalman": [
        "x",
        "P",
        "initialized",
        "lost",
        "coasting",
        "missed",
        "rejections",
        "last_nis",
        "n_axes",
        "gates",
    ],
    "Pid": ["components", "last_output", "integral", "tracking_time_s"],
    "FrameCore": ["config", "marker_ids"],
}


def assert_same(a: object, b: object, where: str) -> None:
    """Rust result `a` and twin result `b` agree (NaN equals NaN)."""
    if a is None or b is None:
        assert a is None and b is None, f"{where}: {a!r} vs {b!r}"
        return
    name = type(a).__name__
    if name in RESULT_PROPERTIES:
        assert type(b).__name__ == name, where
        for prop in RESULT_PROPERTIES[name]:
            pa, pb = getattr(a, prop), getattr(b, prop)
            if prop == "pose_error":
                # The text differs between the backends; that there is one must not.
                assert bool(pa) == bool(pb), f"{where}.{prop}: {pa!r} vs {pb!r}"
            else:
                assert_same(pa, pb, f"{where}.{prop}")
        return
    if isinstance(a, SimpleNamespace):  # a configuration handed back
        assert isinstance(b, SimpleNamespace), where
        a, b = vars(a), vars(b)
    if isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), where
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
        return
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        fa, fb = np.asarray(a), np.asarray(b)
        assert fa.shape == fb.shape, f"{where}: shape {fa.shape} vs {fb.shape}"
        scale = float(np.max(np.abs(fa[np.isfinite(fa)]), initial=1.0))
        assert np.allclose(fa, fb, rtol=RTOL, atol=ATOL * scale, equal_nan=True), (
            f"{where}: {fa!r} vs {fb!r}"
        )
        return
    if isinstance(a, list | tuple):
        assert isinstance(b, list | tuple) and len(a) == len(b), f"{where}: {a!r} vs {b!r}"
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
        return
    if isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str):
        assert a == b, f"{where}: {a!r} vs {b!r}"
        return
    if isinstance(a, int) and isinstance(b, int):
        assert a == b, f"{where}: {a} vs {b}"
        return
    fa, fb = float(a), float(b)  # type: ignore[arg-type]
    assert (math.isnan(fa) and math.isnan(fb)) or math.isclose(
        fa, fb, rel_tol=RTOL, abs_tol=ATOL
    ), f"{where}: {fa!r} vs {fb!r}"


def param_names(fn: Callable[..., Any]) -> list[str]:
    return [p for p in inspect.signature(fn).parameters if p != "self"]


def run(
    fn: Callable[..., Any], call: Call, names: list[str], fresh: bool = True
) -> tuple[str, Any]:
    """('ok', result) or ('err', exception); anything but TypeError, ValueError or
    MemoryError propagates and fails the test. Errors must start with an argument's name.
    With `fresh`, each backend gets its own copy of the arguments."""
    args, kwargs = copy.deepcopy(call) if fresh else call
    try:
        return "ok", fn(*args, **kwargs)
    except (TypeError, ValueError, MemoryError) as err:
        msg = str(err)
        head = msg.split(":", 1)[0].split("[", 1)[0].strip()
        assert head in names, f"{fn.__name__}: error does not start with an argument: {msg!r}"
        return "err", err


def compare(
    outcomes: tuple[tuple[str, Any], tuple[str, Any]], where: str, results: bool = True
) -> bool:
    """Both backends accepted (results agree, if `results`) or both refused (same exception
    type)."""
    (ka, ra), (kb, rb) = outcomes
    assert ka == kb, f"{where}: rust {ka} {ra!r} but twin {kb} {rb!r}"
    if ka == "err":
        assert type(ra) is type(rb) or (
            isinstance(ra, ValueError) and isinstance(rb, ValueError)
        ), f"{where}: rust {ra!r} but twin {rb!r}"
        return False
    if results:
        assert_same(ra, rb, where)
    return True


def check_function(
    name: str, call: Call, same: Callable[[Any, Any, Call], None] | None = None
) -> None:
    """Calls both backends; `same(rust_result, twin_result, call)` replaces the element-wise
    comparison of accepted results where it would measure conditioning, not agreement."""
    fr, ft = getattr(RUST, name), getattr(TWIN, name)
    names = param_names(ft)
    outcomes = (run(fr, call, names), run(ft, call, names))
    if compare(outcomes, f"{name}{call!r}", results=same is None) and same is not None:
        same(outcomes[0][1], outcomes[1][1], call)


FUZZED: dict[str, Callable[..., None]] = {}


def fuzzes(*names: str) -> Callable[[Callable[..., None]], Callable[..., None]]:
    def deco(fn: Callable[..., None]) -> Callable[..., None]:
        for n in names:
            FUZZED[n] = fn
        return fn

    return deco


# --- geometry ----------------------------------------------------------------------------------
@fuzzes("wrap_angle")
@FUZZ
@given(st.one_of(floats(-1e6, 1e6), weird_real()))
def test_wrap_angle(angle: object) -> None:
    check_function("wrap_angle", ((angle,), {}))


@fuzzes("matrix_from_rodrigues")
@FUZZ
@given(
    st.one_of(
        arrays((3,), -4.0, 4.0),
        arrays((3,), -1e-5, 1e-5),
        arrays((3,), -1e160, 1e160),
        weird_array((3,)),
    )
)
def test_matrix_from_rodrigues(rvec: object) -> None:
    check_function("matrix_from_rodrigues", ((rvec,), {}))


@fuzzes("rodrigues_from_matrix", "euler_zyx_from_matrix")
@FUZZ
@given(
    st.one_of(
        arrays((3,), -3.2, 3.2).map(rotation),
        arrays((3,), -3.2, 3.2).map(lambda r: rotation(r) * 1.01),
        st.sampled_from([np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, -1.0, -1.0])]),
        st.builds(lambda: rotation([0.0, math.pi / 2, 0.0])),
        weird_array((3, 3)),
    ),
    st.sampled_from(["rodrigues_from_matrix", "euler_zyx_from_matrix"]),
)
def test_rotation_readouts(rotation_m: object, name: str) -> None:
    check_function(name, ((rotation_m,), {}))


@fuzzes("matrix_from_euler_zyx")
@FUZZ
@given(
    st.tuples(floats(-4.0, 4.0), floats(-2.0, 2.0), floats(-4.0, 4.0)).flatmap(
        lambda v: mutated((v, {}), {"#0": weird_real(), "#1": weird_real(), "#2": weird_real()})
    )
)
def test_matrix_from_euler_zyx(call: Call) -> None:
    check_function("matrix_from_euler_zyx", call)


@st.composite
def lens_calls(draw: st.DrawFn, which: str) -> Call:
    K, dist = draw(cameras())
    n = draw(st.integers(0, 6))
    if which == "undistort_points":
        pts = np.array(draw(arrays((n, 2), -80.0, 80.0))) + K[:2, 2]
        pts = pts.reshape(n, 2)
    else:
        pts = np.array(draw(arrays((n, 2), -0.8, 0.8))).reshape(n, 2)
    return draw(
        mutated(
            ((pts, K, dist), {}),
            {
                "#0": st.one_of(weird_array((3, 2)), arrays((2, 2), -1e300, 1e300)),
                "#1": st.one_of(
                    weird_array((3, 3)),
                    st.sampled_from(
                        [
                            np.array([[0.0, 0, 1], [0, 1, 1], [0, 0, 1]]),
                            np.array([[-5.0, 0, 1], [0, 5, 1], [0, 0, 1]]),
                            np.array([[5.0, 0, 1], [1, 5, 1], [0, 0, 1]]),
                            np.array([[1e-300, 0, 1], [0, 1e308, 1], [0, 0, 1]]),
                        ]
                    ),
                ),
                "#2": st.one_of(weird_array((5,)), arrays((5,), -1e10, 1e10)),
            },
        )
    )


@fuzzes("undistort_points", "distort_points")
@FUZZ
@given(
    st.sampled_from(["undistort_points", "distort_points"]).flatmap(
        lambda w: st.tuples(st.just(w), lens_calls(w))
    )
)
def test_lens(case: tuple[str, Call]) -> None:
    check_function(*case)


# --- homography and pose -----------------------------------------------------------------------
@st.composite
def homography_calls(draw: st.DrawFn) -> Call:
    n = draw(st.integers(0, 8))
    src = np.array(draw(arrays((n, 2), -100.0, 100.0))).reshape(n, 2)
    H = np.eye(3) + np.array(draw(arrays((3, 3), -0.2, 0.2))) * [
        [1, 1, 50],
        [1, 1, 50],
        [1e-3, 1e-3, 0],
    ]
    hom = np.c_[src, np.ones(n)] @ H.T
    dst = hom[:, :2] / hom[:, 2:] + np.array(draw(arrays((n, 2), -1e-3, 1e-3))).reshape(n, 2)
    return draw(
        mutated(
            ((src, dst), {}),
            {
                "#0": st.one_of(weird_array((5, 2)), arrays((5, 2), -1e300, 1e300)),
                "#1": st.one_of(
                    weird_array((5, 2)),
                    st.builds(lambda: np.zeros((n, 2))),
                    st.builds(lambda: np.c_[np.arange(n, dtype=float), np.arange(n) * 2.0]),
                ),
            },
        )
    )


@fuzzes("homography_dlt")
@FUZZ
@given(homography_calls())
def test_homography_dlt(call: Call) -> None:
    def same_mapping(h_rust: np.ndarray, h_twin: np.ndarray, c: Call) -> None:
        # Near-degenerate point sets leave H ill-determined (LAPACK's and nalgebra's SVDs then
        # differ in H itself); both must still map src to the same places.
        src = c[0][0]
        hom = np.c_[src, np.ones(len(src))]
        a, b = hom @ h_rust.T, hom @ h_twin.T
        pa, pb = a[:, :2] / a[:, 2:], b[:, :2] / b[:, 2:]
        spread = float(np.ptp(src)) + 1.0
        assert np.allclose(pa, pb, rtol=0.0, atol=1e-6 * spread), f"{c!r}: {pa!r} vs {pb!r}"

    check_function("homography_dlt", call, same_mapping)


@st.composite
def pose_calls(draw: st.DrawFn) -> Call:
    K, dist = draw(cameras())
    corners = draw(quads(K))
    length = draw(floats(0.01, 2.0))
    return draw(
        mutated(
            ((corners, K, dist, length), {}),
            {
                "#0": st.one_of(
                    weird_array((4, 2)),
                    st.builds(lambda: corners[[0, 2, 1, 3]]),
                    st.builds(lambda: np.repeat(corners[:1], 4, axis=0)),
                    st.builds(lambda: corners * 1e-170),
                    st.builds(lambda: corners * 1e300),
                ),
                "#1": weird_array((3, 3)),
                "#2": st.one_of(weird_array((5,)), arrays((5,), -10.0, 10.0)),
                "#3": st.one_of(weird_real(), st.sampled_from([1e308, 1e-308, -1.0, 1e200])),
            },
        )
    )


@fuzzes("solve_square_pose", "pose_from_homography")
@FUZZ
@given(pose_calls(), st.sampled_from(["solve_square_pose", "pose_from_homography"]))
def test_pose(call: Call, name: str) -> None:
    check_function(name, call)


@st.composite
def marker_maps(draw: st.DrawFn) -> tuple[list[int], np.ndarray, np.ndarray, np.ndarray]:
    """1 to 3 markers placed around the target frame's origin: ids, half lengths, R_T_O,
    t_T_O."""
    n = draw(st.integers(1, 3))
    ids = draw(st.lists(st.integers(0, 1000), min_size=n, max_size=n, unique=True))
    half = np.array(draw(arrays((n,), 0.03, 0.1)))
    rots = np.stack([rotation(draw(arrays((3,), -0.4, 0.4))) for _ in range(n)])
    ts = np.array(draw(arrays((n, 3), -0.3, 0.3))) * [1.0, 1.0, 0.2]
    return ids, half, rots, ts


def project_map(
    K: np.ndarray,
    dist: np.ndarray,
    half: np.ndarray,
    rots: np.ndarray,
    ts: np.ndarray,
    rvec: np.ndarray,
    depth: float,
) -> np.ndarray:
    """(N, 4, 2) corners of the map seen from a camera `depth` in front of T, turned by
    `rvec` from facing it."""
    R_C_T = rotation(rvec) @ np.diag([1.0, -1.0, -1.0])
    out = []
    for h, R, t in zip(half, rots, ts, strict=True):
        obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]]) @ R.T + t
        p = obj @ R_C_T.T + [0.0, 0.0, depth]
        out.append(TWIN.distort_points(np.ascontiguousarray(p[:, :2] / p[:, 2:]), K, dist))
    return np.array(out).reshape(-1, 4, 2)


@st.composite
def marker_set_calls(draw: st.DrawFn) -> Call:
    K, dist = draw(cameras())
    ids, half, rots, ts = draw(marker_maps())
    corners = project_map(
        K, dist, half, rots, ts, np.array(draw(arrays((3,), -0.3, 0.3))), draw(floats(0.8, 3.0))
    )
    corners = corners + np.array(draw(arrays(corners.shape, -0.5, 0.5)))
    n = len(ids)
    return draw(
        mutated(
            ((ids, corners, half, rots, ts, K, dist), {}),
            {
                "#0": st.one_of(
                    st.sampled_from(WRONG_INTS).map(lambda v: [v] * n),
                    st.just([ids[0]] * n),
                    st.sampled_from(WRONG_SCALARS),
                ),
                "#1": st.one_of(
                    weird_array((n, 4, 2)),
                    st.builds(lambda: np.repeat(corners[:, :1], 4, axis=1)),
                    st.builds(lambda: corners * 1e300),
                ),
                "#2": st.one_of(weird_array((n,)), st.just(-half)),
                "#3": st.one_of(weird_array((n, 3, 3)), st.just(rots * 2.0)),
                "#4": weird_array((n, 3)),
                "#5": weird_array((3, 3)),
                "#6": weird_array((5,)),
            },
        )
    )


@fuzzes("solve_marker_set_pose")
@FUZZ
@given(marker_set_calls())
def test_marker_set_pose(call: Call) -> None:
    check_function("solve_marker_set_pose", call)


@st.composite
def pose_solution_calls(draw: st.DrawFn) -> Call:
    rvec = np.array(draw(arrays((3,), -3.0, 3.0)))
    call: Call = (
        (rvec, np.array(draw(arrays((3,), -2.0, 2.0))), rotation(rvec), draw(floats(0.0, 10.0))),
        {},
    )
    return draw(
        mutated(
            call,
            {
                "#0": weird_array((3,)),
                "#1": weird_array((3,)),
                "#2": st.one_of(weird_array((3, 3)), st.just(np.eye(3) * 2.0)),
                "#3": st.one_of(weird_real(), st.just(-1.0)),
            },
        )
    )


@fuzzes("PoseSolution", "PoseSolution.rvec", "PoseSolution.tvec", "PoseSolution.rotation")
@fuzzes("PoseSolution.reprojection_error_px")
@FUZZ
@given(pose_solution_calls())
def test_pose_solution(call: Call) -> None:
    check_function("PoseSolution", call)


@fuzzes("select_pose")
@FUZZ
@given(
    st.lists(pose_solution_calls().filter(lambda c: not c[1]), min_size=0, max_size=3),
    st.one_of(st.none(), arrays((3,), -3.0, 3.0).map(rotation), weird_array((3, 3))),
    st.one_of(st.none(), floats(0.0, 1.0), weird_real(), st.just(1.5)),
    st.sampled_from(["list", "tuple", "generator", "bad element", "not iterable"]),
)
def test_select_pose(calls: list[Call], reference: object, ratio: object, container: str) -> None:
    outcomes = []
    for backend in (RUST, TWIN):
        sols: list[object] = []
        for args, _ in calls:
            with contextlib.suppress(TypeError, ValueError):
                sols.append(backend.PoseSolution(*copy.deepcopy(args)))
        if container == "tuple":
            arg: object = tuple(sols)
        elif container == "generator":
            arg = (s for s in sols)
        elif container == "bad element":
            arg = [*sols, RUST.PoseSolution if backend is TWIN else 3.0]
        elif container == "not iterable":
            arg = 3.0
        else:
            arg = sols
        kwargs = {} if ratio is None else {"ratio_threshold": ratio}
        fn = backend.select_pose
        names = param_names(TWIN.select_pose)
        outcomes.append(run(fn, ((arg, reference), kwargs), names, fresh=False))
    compare((outcomes[0], outcomes[1]), f"select_pose({calls!r}, {reference!r}, {ratio!r})")


# --- stateful classes: a constructor call, then a sequence of method calls --------------------
def check_object(cls: str, ctor: Call, steps: list[tuple[str, Call]]) -> None:
    names = param_names(getattr(TWIN, cls).__init__)
    if cls == "FrameCore":
        names += CONFIG_FIELDS  # the configuration's errors name its attribute
    made = (run(getattr(RUST, cls), ctor, names), run(getattr(TWIN, cls), ctor, names))
    if not compare(made, f"{cls}{ctor!r}", results=False):
        return
    objs = (made[0][1], made[1][1])
    for prop in STATE_PROPERTIES[cls]:
        assert_same(getattr(objs[0], prop), getattr(objs[1], prop), f"{cls}{ctor!r} -> {prop}")
    for i, (method, call) in enumerate(steps):
        mnames = param_names(getattr(objs[1], method))
        outs = (
            run(getattr(objs[0], method), call, mnames),
            run(getattr(objs[1], method), call, mnames),
        )
        where = f"{cls}{ctor!r} step {i}: {method}{call!r}"
        compare(outs, where)
        for prop in STATE_PROPERTIES[cls]:
            assert_same(getattr(objs[0], prop), getattr(objs[1], prop), f"{where} -> {prop}")


@st.composite
def kalman_calls(draw: st.DrawFn) -> tuple[Call, list[tuple[str, Call]]]:
    n = draw(st.integers(1, 4))
    pos = st.lists(floats(0.0, 2.0), min_size=n, max_size=n)
    ctor_kwargs = {
        "gate_nis": draw(st.one_of(st.none(), floats(1.0, 30.0), st.just(math.inf))),
        "max_rejections": draw(st.integers(0, 3)),
        "decay_alpha": draw(floats(0.0, 1.0)),
        "n_max": draw(st.integers(0, 4)),
        "initial_var": draw(floats(0.01, 2.0)),
    }
    ctor = draw(
        mutated(
            (
                (n, draw(pos), draw(pos.map(lambda v: [x + 1e-3 for x in v])), [False] * n),
                ctor_kwargs,
            ),
            {
                "#0": st.one_of(st.sampled_from(WRONG_INTS), st.sampled_from([65, 30000, 2**62])),
                "#1": st.one_of(weird_array((n,)), st.just([1.0] * (n + 1)), st.just("1" * n)),
                "#2": st.one_of(weird_array((n,)), st.just([-1.0] * n), st.just([math.nan] * n)),
                "#3": st.one_of(st.sampled_from(WRONG_BOOLS), st.just([1] * n), st.just(True)),
                "gate_nis": st.one_of(weird_real(), st.just(-1.0)),
                "max_rejections": st.sampled_from(WRONG_INTS),
                "decay_alpha": st.one_of(weird_real(), st.just(1.5)),
                "n_max": st.sampled_from(WRONG_INTS),
                "initial_var": weird_real(),
            },
        )
    )
    z_ok = arrays((n,), -4.0, 4.0)
    step = st.one_of(
        st.tuples(
            st.just("predict"),
            st.one_of(floats(1e-3, 0.5), weird_real(), st.just(1e200)).map(lambda d: ((d,), {})),
        ),
        st.tuples(
            st.just("predicted_state"),
            st.one_of(floats(0.0, 0.5), weird_real(), st.just(1e300)).map(lambda d: ((d,), {})),
        ),
        st.tuples(
            st.just("update"),
            st.tuples(
                st.one_of(z_ok, z_ok.map(lambda z: z * 50.0), weird_array((n,))),
                st.one_of(
                    st.none(),
                    st.lists(st.booleans(), min_size=n, max_size=n),
                    st.lists(st.booleans(), min_size=n, max_size=n).map(np.array),
                    st.sampled_from([[False] * n, [1] * n, "x", np.ones(n)]),
                ),
            ).map(lambda zm: ((zm[0],), {} if zm[1] is None else {"mask": zm[1]})),
        ),
        st.tuples(
            st.just("reset"),
            st.one_of(st.none(), z_ok, weird_array((n,))).map(
                lambda z: ((), {}) if z is None else ((z,), {})
            ),
        ),
        st.tuples(st.just("mark_missed"), st.just(((), {}))),
    )
    return ctor, draw(st.lists(step, max_size=8))


@fuzzes(*(f"PoseKalman.{m}" for m in ["__init__", *STATE_PROPERTIES["PoseKalman"]]))
@fuzzes("PoseKalman", "UpdateResult", "PoseKalman.predict", "PoseKalman.predicted_state")
@fuzzes("PoseKalman.update", "PoseKalman.reset", "PoseKalman.mark_missed")
@FUZZ
@given(kalman_calls())
def test_pose_kalman(case: tuple[Call, list[tuple[str, Call]]]) -> None:
    check_object("PoseKalman", *case)


@st.composite
def pid_calls(draw: st.DrawFn) -> tuple[Call, list[tuple[str, Call]]]:
    kwargs: dict[str, Any] = {
        "ki": draw(floats(0.0, 2.0)),
        "kd": draw(floats(0.0, 0.5)),
        "beta": draw(floats(0.0, 1.0)),
        "derivative_tau_s": draw(st.sampled_from([0.0, 0.05])),
        "output_min": -draw(st.sampled_from([1.0, math.inf])),
        "output_max": draw(st.sampled_from([1.0, math.inf])),
        "rate_limit": draw(st.sampled_from([2.0, math.inf])),
        "anti_windup": draw(st.sampled_from(["clamp", "back_calculation"])),
        "tracking_time_s": draw(st.sampled_from([0.0, 0.3])),
    }
    for k in list(kwargs):
        if draw(st.integers(0, 5)) == 0:
            del kwargs[k]  # the default
    scalar_bad = st.one_of(weird_real(), st.just(-1.0))
    ctor = draw(
        mutated(
            ((draw(floats(0.0, 3.0)),), kwargs),
            {
                "#0": scalar_bad,
                **{k: scalar_bad for k in kwargs if k != "anti_windup"},
                "anti_windup": st.sampled_from(["hold", "", 3, None, b"clamp"]),
            },
        )
    )
    t = [0.0]

    def next_t(dt: float) -> float:
        t[0] += dt
        return t[0]

    value = st.one_of(floats(-5.0, 5.0), floats(-5.0, 5.0), weird_real())
    when = st.one_of(floats(1e-3, 0.2).map(next_t), st.just(-1.0), st.just(1e308), weird_real())
    step = st.one_of(
        st.tuples(
            st.just("step"),
            st.tuples(value, value, when, st.one_of(st.none(), value)).map(
                lambda v: (v[:3], {} if v[3] is None else {"feedforward": v[3]})
            ),
        ),
        st.tuples(st.just("hold"), st.tuples(value, when).map(lambda v: (v, {}))),
        st.tuples(st.just("reset"), st.just(((), {}))),
    )
    return ctor, draw(st.lists(step, max_size=8))


# The frame core's marker map: ids 0..3 around the target, seen from a metre in front.
FRAME_MAP = (
    [0, 1, 2, 3],
    np.array([0.05, 0.05, 0.04, 0.06]),
    np.stack([np.eye(3), np.eye(3), rotation([0.0, 0.3, 0.0]), rotation([0.2, 0.0, 0.0])]),
    np.array([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0], [-0.2, 0.05, 0.0], [0.0, -0.15, 0.02]]),
)


@st.composite
def marker_map_steps(draw: st.DrawFn) -> Call:
    ids, half, rots, ts = FRAME_MAP
    return draw(
        mutated(
            ((list(ids), half, rots, ts), {}),
            {
                "#0": st.one_of(st.just([0, 0, 1, 2]), st.sampled_from(WRONG_SCALARS)),
                "#1": st.one_of(weird_array((4,)), st.just(-half)),
                "#2": st.one_of(weird_array((4, 3, 3)), st.just(rots * 1.5)),
                "#3": weird_array((4, 3)),
            },
        )
    )


@st.composite
def marker_frames(draw: st.DrawFn) -> tuple[object, object]:
    _, half, rots, ts = FRAME_MAP
    seen = draw(st.lists(st.sampled_from([0, 1, 2, 3, 7]), max_size=4, unique=True))
    corners = project_map(
        THESIS_K, THESIS_DIST, np.array([half[min(i, 3)] for i in seen]),
        rots[[min(i, 3) for i in seen]].reshape(-1, 3, 3),
        ts[[min(i, 3) for i in seen]].reshape(-1, 3),
        np.array(draw(arrays((3,), -0.2, 0.2))), draw(floats(0.6, 2.0)),
    )  # fmt: skip
    corners = corners + np.array(draw(arrays(corners.shape, -0.3, 0.3)))
    (got_ids, got_corners), _ = draw(
        mutated(
            ((seen, corners), {}),
            {
                "#0": st.one_of(st.just([1, 1]), st.sampled_from(WRONG_SCALARS)),
                "#1": st.one_of(weird_array((len(seen), 4, 2)), weird_array((2, 4, 2))),
            },
        )
    )
    return got_ids, got_corners


@fuzzes("Pid", "Pid.step", "Pid.hold", "Pid.reset")
@fuzzes(*(f"Pid.{p}" for p in STATE_PROPERTIES["Pid"]))
@FUZZ
@given(pid_calls())
def test_pid(case: tuple[Call, list[tuple[str, Call]]]) -> None:
    check_object("Pid", *case)


THESIS_K = np.array([[248.1442, -0.2630, 308.4223], [0.0, 244.0496, 255.1080], [0.0, 0.0, 1.0]])
THESIS_DIST = np.array([-0.1, 0.01, 0.0, 0.0, 0.0])
BASE_FRAME_KWARGS: dict[str, Any] = dict(
    camera_matrix=THESIS_K, dist_coeffs=THESIS_DIST, marker_length_m=0.1
)
# The configuration's attributes, given as a plain object so that hostile values reach the
# cores' own checks (the dataclass would refuse most of them itself).
BASE_FRAME_CONFIG: dict[str, Any] = dict(vars(FrameCoreConfig()))
CONFIG_FIELDS = list(BASE_FRAME_CONFIG)


@st.composite
def frame_core_calls(draw: st.DrawFn) -> tuple[Call, list[tuple[str, Call]]]:
    kinds: dict[str, st.SearchStrategy[object]] = {}
    for k, v in {**BASE_FRAME_KWARGS, **BASE_FRAME_CONFIG}.items():
        if isinstance(v, np.ndarray):
            kinds[k] = st.one_of(weird_array(v.shape), st.just(-v - 1.0))
        elif isinstance(v, bool):
            kinds[k] = st.sampled_from(WRONG_BOOLS)
        elif isinstance(v, int):
            kinds[k] = st.sampled_from(WRONG_INTS)
        elif isinstance(v, str):
            kinds[k] = st.sampled_from(["hold", 3, None])
        else:
            kinds[k] = st.one_of(weird_real(), st.just(-1.0), st.just(10.0))
    base = copy.deepcopy({**BASE_FRAME_KWARGS, **BASE_FRAME_CONFIG})
    _, drawn = draw(mutated(((), base), kinds))
    config = SimpleNamespace(**{k: drawn.pop(k) for k in CONFIG_FIELDS})
    ctor: Call = ((config,), drawn)
    t = [draw(floats(0.0, 100.0))]

    def times(gap: tuple[float, float]) -> tuple[float, float]:
        t[0] += gap[0]
        return t[0], t[0] + gap[1]

    seen = quads(THESIS_K).map(lambda q: (q - THESIS_K[:2, 2]) * 0.8 + THESIS_K[:2, 2])
    corners = st.one_of(
        seen,
        seen,
        seen,
        st.none(),
        weird_array((4, 2)),
        st.builds(lambda: np.repeat(np.array([[300.0, 250.0]]), 4, axis=0)),
    )
    ok_timing = st.tuples(floats(0.01, 0.1), floats(0.0, 0.05)).map(times)
    timing = st.one_of(
        ok_timing,
        ok_timing,
        ok_timing,
        ok_timing,
        st.tuples(weird_real(), st.just(1.0)),
        st.tuples(st.just(1.0), weird_real()),
        st.just((1e308, 1e308)),
        st.just((-1e308, 0.0)),
    )
    flag = st.one_of(st.none(), st.booleans(), st.sampled_from(WRONG_BOOLS))
    step = st.one_of(
        st.tuples(
            st.just("process"),
            st.tuples(corners, timing, flag, flag).map(
                lambda v: (
                    (v[0], v[1][0], v[1][1]),
                    {k: f for k, f in (("enable_forward", v[2]), ("servo", v[3])) if f is not None},
                )
            ),
        ),
        st.tuples(st.just("reset"), st.just(((), {}))),
        st.tuples(
            st.just("set_standoff"),
            st.one_of(floats(0.05, 2.0), weird_real(), st.just(0.0)).map(lambda v: ((v,), {})),
        ),
        st.tuples(st.just("set_marker_map"), marker_map_steps()),
        st.tuples(
            st.just("process_markers"),
            st.tuples(marker_frames(), timing).map(lambda v: ((*v[0], *v[1]), {})),
        ),
    )
    return ctor, draw(st.lists(step, max_size=8))


@fuzzes("FrameCore", "FrameOutput", "FrameCore.process", "FrameCore.reset", "FrameCore.config")
@fuzzes("FrameCore.process_markers", "FrameCore.set_marker_map", "FrameCore.marker_ids")
@fuzzes("FrameCore.set_standoff", "FrameCore.standoff_m")
@FUZZ
@given(frame_core_calls())
def test_frame_core(case: tuple[Call, list[tuple[str, Call]]]) -> None:
    check_object("FrameCore", *case)


# --- refinement (its entry point only: the detection helper fuzzes the internals) --------------
@st.composite
def refine_calls(draw: st.DrawFn) -> Call:
    h, w = draw(st.integers(8, 48)), draw(st.integers(8, 48))
    image = np.full((h, w), 200, dtype=np.uint8)
    x0, y0 = w // 4, h // 4
    image[y0 : h - y0, x0 : w - x0] = 30
    corners = (
        np.array([[x0, y0], [w - x0, y0], [w - x0, h - y0], [x0, h - y0]], dtype=np.float64)
        - 0.5
        + np.array(draw(arrays((4, 2), -0.7, 0.7)))
    )
    kwargs: dict[str, Any] = {}
    if draw(st.booleans()):
        kwargs["search_px"] = draw(floats(0.5, 4.0))
    return draw(
        mutated(
            ((image, corners), kwargs),
            {
                "#0": st.sampled_from(
                    [
                        image.astype(np.float64),
                        image[None],
                        image[:, ::2],
                        image[:1],
                        np.zeros((0, 5), np.uint8),
                        image.tolist(),
                        None,
                    ]
                ),
                "#1": weird_array((4, 2)),
                "camera_matrix": st.one_of(weird_array((3, 3)), st.just(THESIS_K)),
                "dist_coeffs": st.one_of(weird_array((5,)), st.just(np.zeros(3))),
                "search_px": st.one_of(weird_real(), st.just(100.0), st.just(0.1)),
            },
        )
    )


@fuzzes("refine_quad", "RefineResult")
@FUZZ
@given(refine_calls())
def test_refine_quad(call: Call) -> None:
    check_function("refine_quad", call)


@st.composite
def sample_calls(draw: st.DrawFn) -> Call:
    h, w = draw(st.integers(4, 40)), draw(st.integers(4, 40))
    image = np.asarray(
        draw(st.lists(st.integers(0, 255), min_size=h * w, max_size=h * w)), dtype=np.uint8
    ).reshape(h, w)
    corners = np.array(draw(arrays((4, 2), -2.0, 42.0)))
    uv = np.array(draw(arrays((draw(st.integers(0, 12)), 2), -0.2, 1.2)))
    return draw(
        mutated(
            ((image, corners, uv), {}),
            {
                "#0": st.sampled_from([image.astype(np.float64), image[None], image[:, ::2], None]),
                "#1": weird_array((4, 2)),
                "#2": weird_array((3, 2)),
            },
        )
    )


@fuzzes("sample_quad")
@FUZZ
@given(sample_calls())
def test_sample_quad(call: Call) -> None:
    check_function("sample_quad", call)


# --- the renderer's kernels ------------------------------------------------------------------
def f32_array(shape: Sequence[int], lo: float, hi: float) -> st.SearchStrategy[np.ndarray]:
    return arrays(shape, lo, hi).map(lambda a: np.ascontiguousarray(a, dtype=np.float32))


def weird_f32(shape: Sequence[int]) -> st.SearchStrategy[object]:
    """Something other than a C-contiguous float32 array of `shape`."""
    base = np.ones(tuple(shape), np.float32)
    return st.sampled_from(
        [base.astype(np.float64), base[None], base.tolist(), None, "abc",
         np.ones((*shape[:-1], 7), np.float32), np.asfortranarray(np.ones((3, 4), np.float32)).T,
         np.full(tuple(shape), np.nan, np.float32)]
    )  # fmt: skip


def close_radiance(a: Any, b: Any, call: Call) -> None:
    """float32 radiance of both backends: they differ by float rounding (reciprocals for
    divisions, summation order), never by more than the renderer's parity tolerance."""
    assert a.shape == b.shape and a.dtype == b.dtype == np.float32, call
    assert np.allclose(a, b, rtol=0.0, atol=2e-4, equal_nan=True), call


@st.composite
def trace_calls(draw: st.DrawFn) -> Call:
    h, w = draw(st.integers(1, 4)), draw(st.integers(1, 5))
    rays = draw(f32_array((h, w, 2), -1.5, 1.5))
    yaw = draw(floats(-3.2, 3.2))
    c, sn = math.cos(yaw), math.sin(yaw)
    # the camera's z (optical axis) level, turned about the vertical
    R = np.array([[-sn, 0.0, c], [c, 0.0, sn], [0.0, 1.0, 0.0]])
    p = np.array([draw(floats(-1.0, 2.0)), draw(floats(-1.0, 1.0)), draw(floats(0.1, 1.9))])
    atlas = draw(f32_array((12, 6), 0.0, 1.0))
    room = (-2.0, 3.0, 2.0, 2.0, draw(floats(0.05, 1.0)), draw(floats(0.05, 1.0)))
    rows = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0)
    size = (draw(st.integers(1, 9)), draw(st.integers(1, 7)))
    return draw(
        mutated(
            ((rays, R, p, atlas, room, rows, size), {}),
            {
                "#0": weird_f32((h, w, 2)),
                "#1": weird_array((3, 3)),
                "#2": weird_array((3,)),
                "#3": weird_f32((12, 6)),
                "#4": st.sampled_from(
                    [
                        (3.0, -2.0, 2, 2, 0.1, 0.1),
                        (-2, 3, 2, 2, 0, 0.1),
                        (1.0, 2.0),
                        None,
                        (math.nan,) * 6,
                    ]
                ),
                "#5": st.sampled_from([(0.0,) * 5, None, (math.inf,) * 6, "rows"]),
                "#6": st.sampled_from(
                    [(0, 4), (4,), (1 << 20, 1 << 20), (-1, 3), (2.5, 3), None, (math.nan, 2)]
                ),
            },
        )
    )


@fuzzes("trace_room")
@FUZZ
@given(trace_calls())
def test_trace_room(call: Call) -> None:
    check_function("trace_room", call, same=close_radiance)


@st.composite
def blend_calls(draw: st.DrawFn) -> Call:
    h, w = draw(st.integers(1, 5)), draw(st.integers(1, 6))
    image = draw(f32_array((h, w), 0.0, 1.0))
    rays = draw(f32_array((h, w, 2), -1.0, 1.0))
    x0, y0 = draw(st.integers(0, w - 1)), draw(st.integers(0, h - 1))
    box = (x0, y0, draw(st.integers(x0 + 1, w)), draw(st.integers(y0 + 1, h)))
    H = np.array(draw(arrays((3, 3), -5.0, 5.0)))
    H[2] = (draw(floats(-0.5, 0.5)), draw(floats(-0.5, 0.5)), draw(floats(0.5, 2.0)))
    texture = draw(f32_array((6, 5, 2), 0.0, 1.0))
    n = draw(st.integers(1, 4))
    v_max = draw(st.one_of(st.none(), floats(0.0, 6.0)))
    return draw(
        mutated(
            ((image, rays, box, H, texture, n), {"v_max": v_max}),
            {
                "#0": weird_f32((h, w)),
                "#1": weird_f32((h, w, 2)),
                "#2": st.sampled_from(
                    [(0, 0, 0, 0), (0, 0, w + 1, h), (-1, 0, 1, 1), None, (0, 0, 1), (0.5, 0, 1, 1)]
                ),
                "#3": weird_array((3, 3)),
                "#4": weird_f32((6, 5, 2)),
                "#5": st.sampled_from([0, 9, -1, 2.5, None, True]),
                "v_max": weird_real(),
            },
        )
    )


# A homography near the float64 range: the twin's horizon test overflowed into a warning
# (found by CI's run of this test).
_HUGE_HOMOGRAPHY: Call = (
    (
        np.zeros((1, 6), np.float32),
        np.array([[[0.0, 0.0], [0.0, 1.0]] + [[0.0, 0.0]] * 4], np.float32),
        (0, 0, 2, 1),
        np.full((3, 3), 1e308),
        np.zeros((6, 5, 2), np.float32),
        1,
    ),
    {"v_max": None},
)


@fuzzes("blend_plane")
@FUZZ
@given(blend_calls())
@example(_HUGE_HOMOGRAPHY)
def test_blend_plane(call: Call) -> None:
    """In place: both backends refuse alike, or leave the same image (each its own copy)."""
    names = param_names(TWIN.blend_plane)
    mine = copy.deepcopy(call), copy.deepcopy(call)
    outcomes = (
        run(RUST.blend_plane, mine[0], names, fresh=False),
        run(TWIN.blend_plane, mine[1], names, fresh=False),
    )
    if compare(outcomes, f"blend_plane{call!r}"):
        close_radiance(mine[0][0][0], mine[1][0][0], call)


@st.composite
def bowed_calls(draw: st.DrawFn) -> Call:
    h, w = draw(st.integers(1, 4)), draw(st.integers(1, 9))
    rays = draw(f32_array((h, w, 2), -1.0, 1.0))
    x0, y0 = draw(st.integers(0, w - 1)), draw(st.integers(0, h - 1))
    box = (x0, y0, draw(st.integers(x0 + 1, w)), draw(st.integers(y0 + 1, h)))
    yaw, pitch = draw(floats(-3.0, 3.0)), draw(floats(-1.5, 1.5))
    turn = np.asarray(TWIN.matrix_from_euler_zyx(yaw, pitch, 0.0))
    H = np.array([[300.0, 2.0, 150.0], [-1.0, -300.0, 150.0], [0.01, 0.02, 1.0]])
    p = np.array([draw(floats(-0.5, 0.5)), draw(floats(-0.5, 0.5)), draw(floats(-2.0, 2.0))])
    return draw(
        mutated(
            (
                (rays, box, turn, p, draw(floats(-0.01, 0.01)), draw(floats(0.05, 0.3)),
                 draw(st.integers(0, 8)), H),
                {},
            ),
            {
                "#0": weird_f32((h, w, 2)),
                "#1": st.sampled_from(
                    [(0, 0, 0, 0), (0, 0, w + 1, h), (-1, 0, 1, 1), None, (0, 0, 1), (0.5, 0, 1, 1)]
                ),
                "#2": weird_array((3, 3)),
                "#3": weird_array((3,)),
                "#4": weird_real(),
                "#5": st.one_of(weird_real(), st.just(0.0), st.just(-0.1)),
                "#6": st.sampled_from([-1, 65, 2.5, None, True]),
                "#7": weird_array((3, 3)),
            },
        )
    )  # fmt: skip


def same_to_the_bit(a: Any, b: Any, call: Call) -> None:
    """The bowed sheet's coordinates: the core does the twin's arithmetic exactly."""
    assert a.shape == b.shape and a.dtype == b.dtype == np.float32, call
    assert np.array_equal(a, b, equal_nan=True), call


@fuzzes("bowed_plane_uv")
@FUZZ
@given(bowed_calls())
def test_bowed_plane_uv(call: Call) -> None:
    with np.errstate(all="ignore"):
        check_function("bowed_plane_uv", call, same=same_to_the_bit)


@st.composite
def quantize_calls(draw: st.DrawFn) -> Call:
    h, w = draw(st.integers(1, 4)), draw(st.integers(1, 5))
    radiance = draw(f32_array((h, w), -0.2, 1.2))
    noise = draw(st.one_of(st.none(), f32_array((h, w), -3.0, 3.0)))
    return draw(
        mutated(
            (
                (radiance, draw(floats(0.0, 300.0))),
                {"noise": noise, "noise_sigma": draw(floats(0.0, 5.0))},
            ),
            {
                "#0": weird_f32((h, w)),
                "#1": weird_real(),
                "noise": weird_f32((h, w)),
                "noise_sigma": weird_real(),
            },
        )
    )


def within_a_level(a: Any, b: Any, call: Call) -> None:
    """8-bit frames: the float32 sum's rounding can put a pixel one level apart."""
    assert a.shape == b.shape and a.dtype == b.dtype == np.uint8, call
    assert int(np.max(np.abs(a.astype(np.int16) - b), initial=0)) <= 1, call


@fuzzes("quantize_frame")
@FUZZ
@given(quantize_calls())
def test_quantize_frame(call: Call) -> None:
    check_function("quantize_frame", call, same=within_a_level)


# --- sizes that would not fit in memory are refused before anything is allocated ------------
# --- the simulator's vehicle (its inputs come from sim.physics.vehicle, checked there and in
# _configure; the step is fuzzed with the setpoints the firmware lets through: finite) ---------
VEHICLE_STATE = [
    "x", "y", "z", "vx", "vy", "vz", "yaw", "yaw_rate", "on_ground", "crashed", "t_s",
    "thrust_n", "motor_command", "range_m", "roll", "pitch", "roll_rate", "pitch_rate",
    "specific_force_body",
]  # fmt: skip


@st.composite
def vehicle_calls(draw: st.DrawFn) -> tuple[Call, bool, list[tuple[Any, ...]]]:
    from cfvision.sim.physics.vehicle import VehicleConfig, core_params

    params: dict[str, Any] = dict(core_params(VehicleConfig()))
    dt: object = 0.002
    hostile = draw(st.integers(0, 3))
    if hostile == 1:
        del params[draw(st.sampled_from(sorted(params)))]
    elif hostile == 2:
        params[draw(st.sampled_from(sorted(params)))] = draw(weird_real())
    elif hostile == 3:
        dt = draw(st.one_of(weird_real(), st.just(0.0), st.just(-0.002)))
    mode = st.integers(0, 2)
    value = floats(-5.0, 5.0)
    setpoint = st.builds(
        SimpleNamespace,
        mode_xy=mode, mode_z=mode, mode_yaw=mode, x_m=value, y_m=value, z_m=floats(0.0, 1.5),
        vx_mps=value, vy_mps=value, vz_mps=value, velocity_body=st.booleans(), roll_deg=value,
        pitch_deg=value, yaw_deg=floats(-400.0, 400.0), yaw_rate_deg_s=floats(-300.0, 300.0),
        thrust=floats(0.0, 65535.0),
    )  # fmt: skip
    step = st.tuples(
        setpoint,
        st.booleans(),
        st.tuples(value, value, value),
        floats(3.0, 4.2),
        st.integers(1, 60),
    )
    return ((params, dt, 2, 1), {}), hostile > 0, draw(st.lists(step, max_size=6))


@fuzzes("VehicleCore.MAX_DRAWS_PER_STEP")
def test_vehicle_core_draw_bound() -> None:
    """A constant takes no input to fuzz: the twin's must be the core's (the simulator tops the
    noise up by it, and the core refuses a step below it)."""
    assert _cfcore.VehicleCore.MAX_DRAWS_PER_STEP == TWIN.VehicleCore.MAX_DRAWS_PER_STEP


@fuzzes("VehicleCore", "VehicleCore.dt_s", "VehicleCore.height_above_ground_m")
@fuzzes(*(f"VehicleCore.{n}" for n in VEHICLE_STATE))
@FUZZ
@given(vehicle_calls())
def test_vehicle_core(case: tuple[Call, bool, list[tuple[Any, ...]]]) -> None:
    """A hostile configuration is refused alike (naming the argument); a valid one steps
    alike through random setpoints held for a while (state, estimate and reports to the bit)."""
    from cfvision.sim.physics.vehicle import OnboardEstimate

    configure, hostile, steps = case
    objs = (RUST.VehicleCore(), TWIN.VehicleCore())
    made = tuple(run(o._configure, configure, ["params", "dt_s"]) for o in objs)
    if not compare(made, f"VehicleCore._configure{configure!r}", results=False) or hostile:
        return
    ests = (OnboardEstimate(), OnboardEstimate())
    for o in objs:
        o._set_geometry((-1.5, 4.0, 3.0, 2.5), [((-0.01, 0.0, -0.2, 0.2, 0.0, 1.0), None)], [])
        o.x = 1.0
    rng = np.random.default_rng(len(steps))
    k = 0
    for sp, motors, wind, volts, hold in steps:
        for _ in range(hold):
            k += 1
            draws = rng.standard_normal(5).tolist()
            outs = []
            for o, est in zip(objs, ests, strict=True):
                o._push_noise(draws)
                outs.append(o._step(est, sp, motors, k * 0.002, wind, volts))
            where = f"VehicleCore step {k} {sp!r}"
            assert repr(outs[0]) == repr(outs[1]), where
            assert repr(ests[0]) == repr(ests[1]), where
            for name in [*VEHICLE_STATE, "dt_s"]:
                assert repr(getattr(objs[0], name)) == repr(getattr(objs[1], name)), where
            assert objs[0].height_above_ground_m() == objs[1].height_above_ground_m(), where


def test_sizes_are_bounded_before_allocating(core: ModuleType) -> None:
    with pytest.raises(ValueError, match=r"^n_axes: must be an integer in \[1, 64\]"):
        core.PoseKalman(30000, [1.0] * 30000, [1.0] * 30000, [False] * 30000)
    with pytest.raises(ValueError, match=r"^n_axes"):
        core.PoseKalman(2**70, [1.0], [1.0], [False])
    # Zero-stride views: the shapes are huge, the memory is not.
    many = np.broadcast_to(np.array([0.1, 0.2]), ((1 << 20) + 1, 2))
    K = THESIS_K.copy()
    for fn, name in ((core.undistort_points, "points_px"), (core.distort_points, "points_norm")):
        with pytest.raises(ValueError, match=rf"^{name}: axis 0 has 1048577 entries"):
            fn(many, K, np.zeros(5))
    pairs = np.broadcast_to(np.array([0.1, 0.2]), (100_001, 2))
    with pytest.raises(ValueError, match=r"^src: axis 0 has 100001 entries"):
        core.homography_dlt(pairs, pairs)
    wide = np.broadcast_to(np.zeros(1, np.uint8), (2, (1 << 16) + 1))
    with pytest.raises(ValueError, match=r"^image"):
        core.refine_quad(np.ascontiguousarray(wide), np.zeros((4, 2)))


def test_extreme_inputs_get_one_answer(core: ModuleType) -> None:
    """The issue's example: a huge marker overflows the pose (the twin raised
    ZeroDivisionError, Rust returned inf); both refuse it now, naming an argument."""
    corners = np.array([[300.0, 220.0], [340.0, 220.0], [340.0, 260.0], [300.0, 260.0]])
    for fn in (core.pose_from_homography, core.solve_square_pose):
        with pytest.raises(ValueError, match=r"^(marker_length_m|corners_px): "):
            fn(corners, THESIS_K, np.zeros(5), 1e308)
    with pytest.raises(ValueError, match=r"^marker_length_m: the pose .* overflows"):
        core.pose_from_homography(corners, THESIS_K, np.zeros(5), 1e300)
    # A subnormal length halves to zero (the twin divided by it).
    for fn in (core.pose_from_homography, core.solve_square_pose):
        with pytest.raises(ValueError, match=r"^(marker_length_m|corners_px): "):
            fn(corners, THESIS_K, np.zeros(5), 5e-324)
    with pytest.raises(ValueError, match=r"^dt_s: the covariance overflows"):
        core.PoseKalman(1, [1.0], [1.0], [False]).predict(1e100)


# --- every export is fuzzed ----------------------------------------------------------------------
def test_every_export_is_fuzzed() -> None:
    """A function, class, method or property added to _cfcore without a fuzz entry fails."""
    exported = set()
    for name in dir(_cfcore):
        if name.startswith("_") or name == "BACKEND":
            continue
        exported.add(name)
        obj = getattr(_cfcore, name)
        if isinstance(obj, type) and name not in RESULT_PROPERTIES:
            exported |= {f"{name}.{m}" for m in dir(obj) if not m.startswith("_")}
        elif isinstance(obj, type):
            # Result classes are checked property by property wherever they are returned.
            public = {m for m in dir(obj) if not m.startswith("_")}
            assert public == set(RESULT_PROPERTIES[name]), name
    missing = sorted(exported - set(FUZZED))
    assert not missing, f"no fuzz entry for {missing}"
    twin = {n for n in dir(TWIN) if not n.startswith("_") and n != "BACKEND"}
    assert {n for n in exported if "." not in n} <= twin, "the twin lacks an export"
