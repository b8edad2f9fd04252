"""Calibration: camera intrinsics, hand-eye, and the arm's joint zero offsets and ranges."""
