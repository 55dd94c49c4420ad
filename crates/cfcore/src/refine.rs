//! Sub-pixel quad refinement on a borrowed u8 image.
