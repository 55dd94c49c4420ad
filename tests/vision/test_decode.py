"""`may_hold_code` and `lighter_around`: the cheap tests that skip refining quads that cannot
hold a code."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from cfvision.vision.decode import lighter_around, may_hold_code

MODULES = 8  # ARUCO_MIP_36h12: 6 x 6 bits and the border
CELL_PX = 10
SIDE_PX = MODULES * CELL_PX


def _sheet(marker: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """`marker` (SIDE_PX square) on a white sheet, and its corners (pixel-corner convention
    of the detector: the outline at the square's outer edges)."""
    image = np.full((200, 200), 255, np.uint8)
    image[60 : 60 + SIDE_PX, 60 : 60 + SIDE_PX] = marker
    lo, hi = 60.0 - 0.5, 60.0 + SIDE_PX - 0.5
    corners = np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]], np.float64)
    return image, corners


def test_a_real_marker_may_hold_a_code() -> None:
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_MIP_36H12)
    image, corners = _sheet(cv2.aruco.generateImageMarker(dictionary, 24, SIDE_PX))
    assert may_hold_code(image, corners, MODULES)


@pytest.mark.parametrize("level", [0, 60])
def test_a_quad_dark_all_over_holds_none(level: int) -> None:
    # A chessboard square or a shadow: no module inside brighter than the border.
    image, corners = _sheet(np.full((SIDE_PX, SIDE_PX), level, np.uint8))
    assert not may_hold_code(image, corners, MODULES)


def test_a_faint_inside_is_not_enough() -> None:
    # Inside only a few grey levels above the border: below the contrast it asks for.
    marker = np.full((SIDE_PX, SIDE_PX), 20, np.uint8)
    marker[CELL_PX:-CELL_PX, CELL_PX:-CELL_PX] = 26
    image, corners = _sheet(marker)
    assert not may_hold_code(image, corners, MODULES)
    marker[3 * CELL_PX : 4 * CELL_PX, 3 * CELL_PX : 4 * CELL_PX] = 200  # one white module
    image, corners = _sheet(marker)
    assert may_hold_code(image, corners, MODULES)


def test_a_quad_leaving_the_image_holds_none() -> None:
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_MIP_36H12)
    image, corners = _sheet(cv2.aruco.generateImageMarker(dictionary, 24, SIDE_PX))
    assert not may_hold_code(image, corners + np.array([150.0, 0.0]), MODULES)


def _outline(start: int, side: int) -> np.ndarray:
    """Corners of the square of `side` pixels from pixel (start, start), at its outer edges."""
    lo, hi = start - 0.5, start + side - 0.5
    return np.array([[lo, lo], [hi, lo], [hi, hi], [lo, hi]], np.float64)


def _chessboard_square(quiet_px: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A light chessboard square between dark ones holding a marker `quiet_px` from its edges
    (as ChArUco boards do); the square's corners (what its contour gives) and the marker's."""
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_MIP_36H12)
    square = SIDE_PX + 2 * quiet_px
    image = np.zeros((3 * square, 3 * square), np.uint8)
    image[square : 2 * square, square : 2 * square] = 255
    m0 = square + quiet_px
    image[m0 : m0 + SIDE_PX, m0 : m0 + SIDE_PX] = cv2.aruco.generateImageMarker(
        dictionary, 24, SIDE_PX
    )
    return image, _outline(square, square), _outline(m0, SIDE_PX)


def test_a_light_square_between_dark_ones_is_no_marker_border() -> None:
    # A marker half a module from the square's edges: the square's outer ring of modules
    # falls on the marker's border, so the square looks as if it held a code ...
    image, square, marker = _chessboard_square(CELL_PX // 2)
    assert may_hold_code(image, square, MODULES)
    # ... but its surround is darker than its edge all round: no black border. The marker's
    # quiet zone, half a module wide, is lighter than its border.
    assert not lighter_around(image, square, MODULES)
    assert lighter_around(image, marker, MODULES)


def test_a_wider_light_square_is_no_marker_border_either() -> None:
    image, square, marker = _chessboard_square(2 * CELL_PX)
    assert not may_hold_code(image, square, MODULES)
    assert not lighter_around(image, square, MODULES)
    assert lighter_around(image, marker, MODULES)


def test_a_marker_with_dark_beyond_one_edge_still_counts() -> None:
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_ARUCO_MIP_36H12)
    image, corners = _sheet(cv2.aruco.generateImageMarker(dictionary, 24, SIDE_PX))
    assert lighter_around(image, corners, MODULES)
    image[:, :60] = 0  # an occluder flush with the left edge
    assert lighter_around(image, corners, MODULES)
