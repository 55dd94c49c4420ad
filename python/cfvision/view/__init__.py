"""The Rerun view of a flight: the camera with its detection, the poses in 3-D, time series."""
