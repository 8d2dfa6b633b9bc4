"""The depth's relief (the detector's 5th channel) and what is built on it: the ``surface``
recolouring and the bar proposals."""

import json
import math

import cv2
import numpy as np

from ec_perception.detector.augment import Sample, augment, recolour_surface
from ec_perception.detector.proposals import SCORE, bar_proposals
from ec_perception.detector.relief import SCALE_M, relief
from ec_perception.half_turn import wrap_half_turn
from ec_perception.sim.detector_host import bar_prior

H, W = 240, 320


def _front_with_a_bar(z: float = 0.4, height: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """A flat front at ``z`` filling the left 3/4 of the image, the floor 1 m away beyond it, and
    a bar 160 px long, 12 px wide, ``height`` nearer than the front, across its middle."""
    depth = np.full((H, W), 1.0, np.float32)
    depth[:, :240] = z
    depth[114:126, 40:200] = z - height
    rgb = np.zeros((H, W, 3), np.uint8)
    rgb[:, :240] = (170, 130, 90)  # oak
    rgb[114:126, 40:200] = (200, 202, 206)  # silver
    rgb[:, 240:] = (30, 30, 30)
    return rgb, depth


def test_the_relief_is_the_height_of_a_narrow_part_and_zero_on_surfaces_and_steps():
    _, depth = _front_with_a_bar(height=0.02)
    r = relief(depth)
    assert r.shape == (H, W) and r.dtype == np.float32
    assert abs(float(np.median(r[116:124, 60:180])) - 0.02 / SCALE_M) < 0.05
    assert float(r[30:90, 20:220].max()) < 0.02, "the front itself stands out of nothing"
    assert float(r[:, 204:280].max()) < 0.02, "a step to the floor behind is not a raised part"
    # The same bar nearer the camera: the window is metric, so the relief stays its height.
    _, near = _front_with_a_bar(z=0.15, height=0.02)
    assert abs(float(np.median(relief(near)[116:124, 60:180])) - 0.02 / SCALE_M) < 0.05
    # No depth (0) is far, not a hole that stands out.
    holes = depth.copy()
    holes[10:20, 10:20] = 0.0
    assert float(relief(holes)[12:18, 12:18].max()) < 0.02


def test_surface_recolours_the_whole_bar_and_its_front_never_the_box_alone():
    rgb, depth = _front_with_a_bar()
    box = (110.0, 110.0, 130.0, 130.0)  # the label square: the bar's middle only
    s = Sample(rgb, depth, box, 0.0)
    bar_changed = front_changed = 0
    for seed in range(16):
        a = recolour_surface(s, np.random.default_rng(seed))
        assert np.array_equal(a.rgb, recolour_surface(s, np.random.default_rng(seed)).rgb), "seeded"
        assert np.array_equal(a.depth, s.depth) and a.box == s.box and a.yaw == s.yaw
        ends, middle = a.rgb[118, [45, 195]], a.rgb[118, 120]
        assert np.array_equal(ends[0], middle) and np.array_equal(ends[1], middle), f"seed {seed}: the bar is one colour end to end"
        bar_changed += int(not np.array_equal(middle, rgb[118, 120]))
        front = a.rgb[40:100, 20:220].reshape(-1, 3)
        assert (front == front[0]).all(), f"seed {seed}: the front is one colour"
        front_changed += int(not np.array_equal(front[0], rgb[40, 20]))
        assert np.array_equal(a.rgb[:, 250:], rgb[:, 250:]), f"seed {seed}: the floor behind is not the front's plane"
    assert bar_changed == 16 and 3 <= front_changed <= 13
    assert recolour_surface(Sample(rgb, depth, None, None), np.random.default_rng(0)).rgb is rgb, "a negative has no part"


def test_augment_applies_surface_by_chance():
    rgb, depth = _front_with_a_bar()
    s = Sample(rgb, depth, (110.0, 110.0, 130.0, 130.0), 0.0)
    repainted = sum(not np.array_equal(augment(s, np.random.default_rng(i), "surface", flips=False).rgb[118, 45], rgb[118, 45]) for i in range(20))
    assert 3 <= repainted <= 20


def _bar_depth(length_px: int, width_px: int, z: float = 0.3, height: float = 0.03, angle: float = 0.0) -> np.ndarray:
    """A front at ``z`` with a bar ``height`` nearer, centred in the image, turned by ``angle``."""
    depth = np.full((H, W), z, np.float32)
    mask = np.zeros((H, W), np.uint8)
    pts = cv2.boxPoints(((160.0, 120.0), (float(length_px), float(width_px)), math.degrees(angle))).astype(np.int32)
    cv2.fillConvexPoly(mask, pts, 1)
    depth[mask.astype(bool)] = z - height
    return depth


def test_a_bar_of_the_learned_length_is_proposed_at_its_middle_with_the_fingers_across():
    # 0.12 m at 0.27 m (the bar's face) is 137 px on the 308 px camera; 0.022 m is 25 px.
    for angle in (0.0, 0.5, -1.2):
        found = bar_proposals(_bar_depth(137, 25, angle=angle), length_m=0.12, grasp_width_m=0.022)
        assert len(found) == 1, angle
        d = found[0]
        assert d.score == SCORE
        cu, cv = 0.5 * (d.box[0] + d.box[2]), 0.5 * (d.box[1] + d.box[3])
        assert abs(cu - 160) < 2 and abs(cv - 120) < 2
        assert abs((d.box[2] - d.box[0]) - 0.022 * 308 / 0.27) < 2, "the box is the label's: a grasp-width square"
        yaw = 0.5 * math.atan2(d.sin2, d.cos2)
        assert abs(wrap_half_turn(yaw - angle - math.pi / 2)) < 0.05, f"the fingers close across the bar ({angle})"


def test_no_proposal_for_parts_of_another_shape_or_size():
    assert bar_proposals(_bar_depth(137, 90), 0.12, 0.022) == [], "a block is not a bar"
    assert bar_proposals(_bar_depth(300, 25), 0.12, 0.022) == [], "twice as long"
    assert bar_proposals(_bar_depth(40, 25), 0.12, 0.022) == [], "a third as long, in full view"
    assert bar_proposals(np.full((H, W), 0.3, np.float32), 0.12, 0.022) == []
    assert bar_proposals(_bar_depth(137, 25), 0.0, 0.022) == [], "no learned length"


def test_only_a_bar_handles_model_gets_proposals():
    bar = {"yaw_prior": json.dumps({"cue": "part_axis"}), "knob_prior": json.dumps({"length": 0.126}), "grasp_width": "0.0219"}
    assert bar_prior(bar) == (0.126, 0.0219)
    assert bar_prior({**bar, "yaw_prior": json.dumps({"cue": "edges"})}) is None, "a knob"
    assert bar_prior({**bar, "knob_prior": "{}"}) is None
    assert bar_prior({**bar, "grasp_width": "wide"}) is None
    assert bar_prior({}) is None


def test_the_training_recipe_follows_the_grasped_part():
    from ec_perception.detector.train import auto_recipe

    assert auto_recipe({"yaw_prior": json.dumps({"cue": "part_axis"})}) == ("rgbd-relief", "surface")
    assert auto_recipe({"yaw_prior": json.dumps({"cue": "edges"})}) == ("rgbd", "knob")
    assert auto_recipe({}) == ("rgbd", "knob")
    assert auto_recipe({"yaw_prior": "not json"}) == ("rgbd", "knob")
