"""The array type aliases, one set for the whole package (shapes in the docstrings that
use them)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

#: Any float64 array.
F64 = NDArray[np.float64]
#: Joint angles [rad], shape (n_joints,).
JointVector = NDArray[np.float64]
#: A BGR uint8 image, H x W x 3.
ImageBGR = NDArray[np.uint8]
#: A homogeneous transform, 4 x 4 (``T_a_b`` maps points from frame b to frame a).
Transform = NDArray[np.float64]
#: Pixel points, N x 2 (u right, v down; pixel centres at integers).
PixelPoints = NDArray[np.float64]
