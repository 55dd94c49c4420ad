//! Normalised DLT homography.
