"""Subcommands of the `cfvision` CLI, one module each (see cfvision.cli)."""

import os

# The command line decodes images users name (`cfvision detect`). OpenCV lets a header claim
# up to 2^30 pixels (3 GB for a colour frame, from a file of a few bytes, or a real
# decompression bomb) and reads this limit once, when it is loaded: so it is lowered here,
# before any command imports cv2 (2^27 pixels: 134 Mpx, more than any camera here makes).
# Set the variable yourself to choose another.
MAX_IMAGE_PIXELS = 1 << 27
os.environ.setdefault("OPENCV_IO_MAX_IMAGE_PIXELS", str(MAX_IMAGE_PIXELS))
