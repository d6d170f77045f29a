"""The miss sheet on a hand-made frame whose every miss has a known reason."""

import json
from dataclasses import dataclass

import numpy as np
import pytest

from proto.messages import CHANNEL_FPHT, CHANNEL_UON, CameraModel
from services.common.stixels import make_columns
from services.eval.misses import MissSheet
from services.eval.runner import Evaluation, FrameResult, run_frames, write_report
from services.eval.tally import GtObject

CAM = CameraModel(fx=229.2, fy=229.2, u0=50.0, v0=20.0, baseline_m=0.2, height_m=1.2, pitch_rad=0.0,
                  width=100, height=60)


@dataclass
class Ref:
    stem: str


@dataclass
class Frame:
    labels: np.ndarray
    instances: np.ndarray
    camera: CameraModel
    left: np.ndarray
    ref: Ref

    def instances_gt(self):
        return [GtObject(int(i), 10.0 + i % 1000, 0.2, 10.0) for i in np.unique(self.instances[self.instances > 0])]


def frame():
    """Four 10×8 obstacles on free space: A found, B seen by UON below threshold, C touched, D alone."""
    labels = np.ones((60, 100), np.uint8)
    instances = np.zeros((60, 100), np.int32)
    for k, u in enumerate((5, 30, 55, 80)):
        labels[40:50, u:u + 8] = 2
        instances[40:50, u:u + 8] = 2001 + k
    return Frame(labels, instances, CAM, np.full((60, 100, 3), 90, np.uint8), Ref("scene_000000_000007"))


def cols(*boxes, channels=CHANNEL_UON, confidence=0.9):
    u, w, v0, v1 = zip(*boxes)
    n = len(u)
    return make_columns(n, u=u, width=w, v_top=v0, v_bottom=v1, channels=[channels] * n,
                        confidence=[confidence] * n, distance_m=[12.0] * n)


def result():
    uon = cols((5, 8, 40, 49), (30, 8, 40, 49))
    fpht = cols((55, 8, 20, 49), (70, 4, 10, 20), channels=CHANNEL_FPHT)  # 55: 30 rows tall, 10 on C
    prob = cols((5, 8, 40, 49), (70, 4, 10, 20), channels=CHANNEL_FPHT)  # finds A, and one false positive
    cands = cols((5, 8, 40, 49), (30, 8, 40, 49), confidence=0.4)
    methods = {"uon": uon, "fpht": fpht, "fusion-prob": prob}
    return FrameResult(methods=methods, candidates=cands)


def test_every_miss_has_its_reason_and_the_frame_it_belongs_to(tmp_path):
    sheet = MissSheet("fusion-prob")
    evaluation = Evaluation(["uon", "fpht", "fusion-prob"], sheet=sheet)
    run_frames([frame()], lambda f: result(), evaluation)
    reasons = {mi.instance_id: mi.reason for mi in sheet.misses}
    assert reasons == {2002: "uon below threshold", 2003: "touched, < 50 % on it", 2004: "nothing"}
    assert {mi.frame for mi in sheet.misses} == {"scene_000000_000007"}
    assert [mi.best_confidence for mi in sheet.misses] == [pytest.approx(0.4), None, None]
    (fp,) = sheet.false_positives
    assert fp.channels == ["fpht"] and fp.frame == "scene_000000_000007"
    assert sheet.summary() == {"method": "fusion-prob", "misses": 3,
                               "miss_reasons": {"uon below threshold": 1, "touched, < 50 % on it": 1, "nothing": 1},
                               "false_positives": 1, "false_positives_by_channel": {"fpht": 1}}

    files = write_report(evaluation.metrics("hand-made", "test"), tmp_path, sheet)
    doc = json.loads(files["misses"].read_text())
    assert len(doc["miss_list"]) == 3 and len(doc["false_positive_list"]) == 1
    assert files["misses_sheet"].exists() and files["false_positives_sheet"].exists()
    assert "3 missed instances" in files["table"].read_text()


def test_a_report_without_the_sheet_leaves_no_earlier_sheet_behind(tmp_path):
    """The same folder reused for an FPHT-only run: the miss sheet of the run before is not this run's."""
    sheet = MissSheet("fusion-prob")
    evaluation = Evaluation(["uon", "fpht", "fusion-prob"], sheet=sheet)
    run_frames([frame()], lambda f: result(), evaluation)
    first = write_report(evaluation.metrics("hand-made", "test"), tmp_path, sheet)
    assert first["misses"].exists() and first["misses_sheet"].exists()
    only_fpht = Evaluation(["fpht"])
    run_frames([frame()], lambda f: result(), only_fpht)
    second = write_report(only_fpht.metrics("hand-made", "test"), tmp_path)
    assert "misses" not in second
    assert not (tmp_path / "misses.json").exists() and not (tmp_path / "misses_sheet.png").exists()
    assert not (tmp_path / "false_positives_sheet.png").exists()
    assert second["metrics"].exists() and second["table"].exists()
