"""Capture sources (device, file, stream, simulator) and the latest-frame thread."""
