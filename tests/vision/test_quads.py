"""The detector's per-candidate helpers: QuadSet (its same-marker test, a bounding-box reject
in front of the point-in-quad test) must answer as the plain test over every quad, and the
checks' row medians must be numpy's."""

from __future__ import annotations

import numpy as np

from cfvision.vision.quads import QuadSet, inside_any


def _square(centre: np.ndarray, side: float, angle: float) -> np.ndarray:
    # Clockwise in the image (y down), as OpenCV orders its corners.
    unit = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]) * side / 2
    c, s = np.cos(angle), np.sin(angle)
    return centre + unit @ np.array([[c, -s], [s, c]]).T


def test_quadset_agrees_with_inside_any_on_random_points() -> None:
    rng = np.random.default_rng(3)
    quads = [
        _square(rng.uniform(0, 600, 2), rng.uniform(10, 80), rng.uniform(0, 2 * np.pi))
        for _ in range(30)
    ]
    qs = QuadSet(quads)
    nested = [q.tolist() for q in quads]
    hits = 0
    for _ in range(5000):
        p = (float(rng.uniform(-20, 620)), float(rng.uniform(-20, 620)))
        got = qs.contains(p)
        assert got == inside_any(p, nested)
        hits += got
    # Both answers occur: the test is not passed by a set that always says no (or yes).
    assert 0 < hits < 5000


def test_quadset_grows_and_tests_corners_and_edges_as_inside() -> None:
    qs = QuadSet()
    assert len(qs) == 0 and not qs.contains((5.0, 5.0))
    qs.add(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]))
    assert len(qs) == 1
    assert qs.contains((5.0, 5.0))
    assert qs.contains((10.0, 5.0))  # on an edge: inside, as inside_any has it
    assert qs.contains((0.0, 0.0))  # a corner
    assert not qs.contains((10.0001, 5.0))
    assert not qs.contains((5.0, -0.0001))


def test_row_medians_equal_numpys() -> None:
    # The edge and border checks take their medians by one sort: the values must be numpy's
    # (odd and even row lengths), or a check's threshold would move.
    from cfvision.vision.decode import _median_rows

    rng = np.random.default_rng(5)
    for n in (5, 6, 24, 25):
        a = rng.uniform(0, 255, (8, n))
        assert np.array_equal(_median_rows(a), np.median(a, axis=1))
