"""Where FPHT loses an instance (services.fpht.trace), on rendered native-resolution scenes."""

import numpy as np
import pytest

from services.camera.laf import FrameRef, LafFrame
from services.fpht.config import FphtConfig
from services.fpht.trace import STAGES, trace_frames
from tests.fpht import scenes

pytestmark = pytest.mark.slow


def traced(name, **cfg):
    r = scenes.scene_native(name)
    frame, disp = scenes.native_messages(name)
    f = LafFrame(ref=FrameRef(name, 0, 0), left=r.left, right=r.right, camera=r.camera, disparity=r.disparity,
                 labels=r.labels, instances=r.instances)
    return trace_frames([(frame, disp, f)], FphtConfig(**cfg))


def test_a_found_box_is_no_miss_and_an_unreachable_gamma_loses_it_at_the_test():
    found = traced("box5", gamma=16.0, gamma_far=16.0)
    assert (found["instances"], found["detected"], found["false_positives"], found["misses"]) == (1, 1, 0, [])
    lost = traced("box5", gamma=1e4, gamma_far=1e4)
    (miss,) = lost["misses"]
    assert miss["stage"] == "T below gamma" and miss["band"] == "far"
    assert lost["stages"]["T below gamma"] == 1 and sum(lost["stages"].values()) == 1


def test_points_without_evidence_enough_for_a_cluster_are_lost_to_the_cluster_rules():
    lost = traced("box5", gamma=16.0, gamma_far=16.0, min_cluster_t_sum=1e6)
    (miss,) = lost["misses"]
    assert miss["stage"] == "cluster rules"


def test_a_box_nearer_than_the_grid_reaches_is_off_it():
    """A grid that ends at the road 35 m away has no patch on a box at 20 m."""
    lost = traced("box5", gamma=16.0, gamma_far=16.0, min_distance_m=35.0)
    (miss,) = lost["misses"]
    assert miss["stage"] == "off the grid"
    assert set(lost["stages"]) == set(STAGES)
