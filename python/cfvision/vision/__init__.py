"""Marker detection, calibration files and drawing."""

# --- detection (vision/detector.py) ---
from cfvision.vision.detector import Detection as Detection
from cfvision.vision.detector import DetectionQuality as DetectionQuality
from cfvision.vision.detector import MarkerDetector as MarkerDetector
from cfvision.vision.detector import MarkerPose as MarkerPose
