"""The close-range class check names the aligned block, not a box over it and a neighbour.

Regression: on the crowded table (``bench pick --scene sim/crowded.toml``, arm4, seed 2) the
detections above an aligned cat held one box over two touching blocks, labelled bird and
scoring 0.927, which held the square's centre too; the best-scoring box holding the centre
renamed the cat a bird and it went into the bird bin. These are that frame's detections.
"""

from __future__ import annotations

import numpy as np

from picker.detection.detection import Detection, box_iou
from picker.task.targeting import label_at

# the aligned square (fiducial centres) at s*, about 78 px across at close range
_C = np.array([329.5, 226.2])
_SQUARE = _C + 39.0 * np.array([[-1.0, -1], [1, -1], [1, 1], [-1, 1]])
_SCALE = 0.03 / 0.021  # block side / fiducial square side (sim/crowded.toml)

_SEEN = [
    Detection((61, 69, 169, 172), "fish", 0.962),
    Detection((233, 298, 339, 400), "turtle", 0.953),
    Detection((284, 129, 527, 279), "bird", 0.927),  # over the cat and its neighbour
    Detection((288, 171, 400, 292), "cat", 0.893),  # the cat itself
    Detection((360, 121, 515, 248), "turtle", 0.855),
]


class TestCorrectness:
    def test_recorded_crowded_frame_names_the_cat(self):
        assert label_at(_SEEN, _SQUARE, _SCALE) == "cat"

    def test_the_old_rule_was_fooled_by_this_frame(self):
        # best score among boxes holding the centre: the rule this replaces
        inside = [d for d in _SEEN if d.box_px[0] <= _C[0] <= d.box_px[2]]
        inside = [d for d in inside if d.box_px[1] <= _C[1] <= d.box_px[3]]
        assert max(inside, key=lambda d: d.score).label == "bird"

    def test_rotated_block_matches_its_axis_aligned_box(self):
        a = np.radians(30.0)
        R = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        sq = _C + (_SQUARE - _C) @ R.T
        outline = _C + (sq - _C) * _SCALE
        box = (*outline.min(axis=0), *outline.max(axis=0))
        tight = Detection(tuple(float(v) for v in box), "fish", 0.6)
        assert label_at([tight, _SEEN[2]], sq, _SCALE) == "fish"


class TestEdgeCases:
    def test_no_box_of_the_block_keeps_the_survey_label(self):
        # only neighbours' boxes and the wide one: none overlaps the block's outline enough
        others = [d for d in _SEEN if d.label != "cat"]
        assert label_at(others, _SQUARE, _SCALE) is None

    def test_no_detections(self):
        assert label_at([], _SQUARE, _SCALE) is None

    def test_iou_of_disjoint_and_degenerate_boxes(self):
        assert box_iou((0, 0, 1, 1), (2, 2, 3, 3)) == 0.0
        assert box_iou((0, 0, 0, 0), (0, 0, 0, 0)) == 0.0
        assert box_iou((0, 0, 2, 2), (0, 0, 2, 2)) == 1.0
