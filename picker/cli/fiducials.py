"""``picker bench fiducials``: red-fiducial extraction time and centroid accuracy (JSON).

Thin: the benchmark is :func:`picker.bench.fiducials.bench_fiducials`. Time it on one core
(``taskset -c 0 picker bench fiducials``): the speed target is per frame on one core.
"""

from __future__ import annotations

import argparse
import json

from picker.cli.options import positive_int, seed


def register(commands: argparse._SubParsersAction, bench: argparse._SubParsersAction) -> None:
    b = bench.add_parser(
        "fiducials",
        help="fiducial extraction per 640x480 frame: time and centroid error vs ground truth",
        description=(
            "Render frames from the simulated rig (half near the survey pose, half 0.08-0.22 m "
            "above a block, with the scene's lighting, noise and blur), run the red-blob "
            "extraction (with the camera model: distortion-corrected centroids) on each full "
            "frame and print JSON: frames, extract_ms_median, extract_ms_p95, "
            "centroid_rms_px, centroid_max_px, detected_fraction, fiducials, "
            "unmatched_blobs, centroid, centroid_rms_px_centre, centroid_rms_px_border "
            "(true centre in the image's outer fifth), baseline_ms_median (full-frame HSV "
            "threshold + connected components on the same frames), extract_ratio, baseline, "
            "undistort. Run under `taskset -c 0` for the one-core figure."
        ),
    )
    b.add_argument(
        "--frames", type=positive_int, default=200, help="frames to time (default: %(default)s)"
    )
    b.add_argument("--seed", type=seed, default=0, help="world and views (default: %(default)s)")
    b.add_argument("--scene", default=None, help="scene file (default: sim/default.toml)")
    b.add_argument(
        "--config", default=None, help="fiducial config (default: calibration/fiducials.toml)"
    )
    b.set_defaults(func=cmd_bench_fiducials)


def cmd_bench_fiducials(args: argparse.Namespace) -> int:
    from picker.bench.fiducials import bench_fiducials
    from picker.fiducials import load_config

    cfg = load_config(args.config)
    print(json.dumps(bench_fiducials(args.frames, args.seed, args.scene, cfg)))
    return 0
