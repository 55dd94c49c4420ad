"""Marker detection, calibration files and drawing."""

# --- calibration (vision/calibration.py) ---
from cfvision.vision.calibration import BUILTIN_CALIBRATIONS as BUILTIN_CALIBRATIONS
from cfvision.vision.calibration import CalibrationError as CalibrationError
from cfvision.vision.calibration import CameraCalibration as CameraCalibration

# --- detection (vision/detector.py) ---
from cfvision.vision.detector import Detection as Detection
from cfvision.vision.detector import DetectionQuality as DetectionQuality
from cfvision.vision.detector import MarkerDetector as MarkerDetector
from cfvision.vision.detector import MarkerPose as MarkerPose
