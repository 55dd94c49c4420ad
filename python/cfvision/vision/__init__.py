"""Marker detection, calibration files and drawing."""

# --- calibration (vision/calibration.py) ---
from cfvision.vision.calibration import BUILTIN_CALIBRATIONS as BUILTIN_CALIBRATIONS
from cfvision.vision.calibration import CalibrationError as CalibrationError
from cfvision.vision.calibration import CameraCalibration as CameraCalibration

# --- detection (vision/detector.py, vision/detections.py) ---
from cfvision.vision.detections import Detection as Detection
from cfvision.vision.detections import DetectionQuality as DetectionQuality
from cfvision.vision.detections import MarkerPose as MarkerPose
from cfvision.vision.detector import MarkerDetector as MarkerDetector
