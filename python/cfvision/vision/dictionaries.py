"""OpenCV's predefined marker dictionaries by name ("ARUCO_MIP_36h12", "DICT_4X4_50",
"APRILTAG_36h11", ...; the DICT_ prefix and letter case are optional)."""

from __future__ import annotations

from functools import lru_cache

import cv2


def dictionary_names() -> list[str]:
    """Every predefined dictionary this OpenCV knows, without the DICT_ prefix (OpenCV has
    some under two spellings, e.g. APRILTAG_36h11 and APRILTAG_36H11: the mixed-case one)."""
    names: dict[str, str] = {}
    for n in sorted(dir(cv2.aruco)):
        if n.startswith("DICT_"):
            key = n[5:].upper()
            if key not in names or n[5:] != key:
                names[key] = n[5:]
    return sorted(names.values())


def dictionary_id(name: str) -> int:
    """cv2.aruco's constant for a predefined dictionary name."""
    if not isinstance(name, str):
        raise TypeError(f"dictionary: expected a name, got {type(name).__name__}")
    key = name.strip().upper()
    if key.startswith("DICT_"):
        key = key[5:]
    for known in dictionary_names():
        if known.upper() == key:
            value = getattr(cv2.aruco, "DICT_" + known)
            if isinstance(value, int):
                return value
    raise ValueError(f"dictionary: unknown dictionary {name!r}; one of {dictionary_names()}")


@lru_cache(maxsize=32)
def aruco_dictionary(name: str) -> cv2.aruco.Dictionary:
    """The cv2.aruco.Dictionary for a name (cached; treat it as read-only)."""
    return cv2.aruco.getPredefinedDictionary(dictionary_id(name))
