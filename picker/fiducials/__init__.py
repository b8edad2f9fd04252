"""Red corner fiducials: blob extraction, grouping into a block's four corners, tracking.

Each block carries four red squares at its top-face corners (seed 003, section 3.3). One
control cycle runs::

    cands = find_squares(image_bgr, cfg, camera, roi)   # 4-blob near-squares, best first
    tracker = CornerTracker(cfg, cands[0].corners_px)   # once, when a block is picked
    result = tracker.update(extract_blobs(next_image, cfg, roi, camera))  # every frame after

:func:`find_squares` is the one way to find squares whose corners become geometry (survey,
alignment acquisition, look-closer): it always corrects centroids for the lens distortion
(a distorted square's pixel centroid is not the image of its centre); its docstring states
the policy. Elsewhere pass the camera model wherever there is one, for the same correction.

Conventions: pixel coordinates are OpenCV's (pixel centres at integers, x right, y down);
points are rows (``N x 2``); a region of interest is ``(x0, y0, x1, y1)`` in pixels.

Modules, one concept each: :mod:`~picker.fiducials.config` (thresholds and their file),
:mod:`~picker.fiducials.blobs` (threshold, components, shape filters),
:mod:`~picker.fiducials.centroids` (redness weights, the lens-distortion correction),
:mod:`~picker.fiducials.corners` (corner order, grouping into squares) and
:mod:`~picker.fiducials.tracking` (identities from frame to frame). Import from here.
"""

from __future__ import annotations

from picker.fiducials.blobs import Blob, Roi, extract_blobs, red_mask
from picker.fiducials.config import FiducialConfig, load_config
from picker.fiducials.corners import Corners, extract, find_squares, group_squares, order_corners
from picker.fiducials.tracking import CornerTracker, TrackResult

__all__ = [
    "Blob",
    "CornerTracker",
    "Corners",
    "FiducialConfig",
    "Roi",
    "TrackResult",
    "extract",
    "extract_blobs",
    "find_squares",
    "group_squares",
    "load_config",
    "order_corners",
    "red_mask",
]
