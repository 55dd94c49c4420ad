"""MarkerDetector with a target and the other ids of a marker map (`also_ids`): the map's
markers are reported with the target, others are not, and they are found without it."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from cfvision.vision import MarkerDetector
from cfvision.vision.dictionaries import aruco_dictionary

DICT = "ARUCO_MIP_36h12"
SIDE_PX = 120


def board(ids: list[int]) -> np.ndarray:
    """A white frame with the markers side by side, fronto-parallel (no lens)."""
    img = np.full((300, 200 + 180 * len(ids)), 255, dtype=np.uint8)
    for k, marker_id in enumerate(ids):
        m = cv2.aruco.generateImageMarker(aruco_dictionary(DICT), marker_id, SIDE_PX)
        x = 100 + 180 * k
        img[90 : 90 + SIDE_PX, x : x + SIDE_PX] = m
    return np.asarray(cv2.GaussianBlur(img, (3, 3), 0.8), dtype=np.uint8)


@pytest.mark.parametrize("backend", ["rust", "python"])
def test_the_maps_other_ids_are_reported_with_the_target(backend: str) -> None:
    img = board([24, 25, 26, 40])
    only_target = MarkerDetector(DICT, 0.2, None, backend, target_id=24)
    assert sorted(d.id for d in only_target.detect(img)) == [24]
    mapped = MarkerDetector(DICT, 0.2, None, backend, target_id=24, also_ids={25, 26})
    assert sorted(d.id for d in mapped.detect(img)) == [24, 25, 26]
    # Without the target in view the map's markers are still found.
    fresh = MarkerDetector(DICT, 0.2, None, backend, target_id=24, also_ids={25, 26})
    assert sorted(d.id for d in fresh.detect(board([25, 40, 26]))) == [25, 26]


def test_also_ids_must_be_ids_of_the_dictionary() -> None:
    with pytest.raises(ValueError, match=r"^also_ids: must be ids in"):
        MarkerDetector(DICT, 0.2, target_id=24, also_ids=[25, 5000])
