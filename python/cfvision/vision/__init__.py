"""Marker detection, calibration files and drawing."""
