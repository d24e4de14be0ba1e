"""``pose.max_age_s`` is enforced on ``Pose_Age``: old samples are refused and counted."""

from __future__ import annotations

import math
from functools import cache

import pytest

from hil.plant_config import load_plant
from hil.sil import Rig
from omr_fw.bake import bake
from omr_fw.config import Config, load_config
from omr_fw.kinematics import MecanumKinematics
from omr_fw.runtime.estimator import PoseEstimator
from omr_fw.runtime.states import Fault, State
from omr_fw.tables import Tables

KIN = MecanumKinematics.from_config(Config())


@cache
def setup(source: str) -> tuple[Config, Tables]:
    cfg = load_config(None, [f"pose.source={source}"])
    return cfg, bake(cfg)


def test_a_sample_older_than_max_age_is_rejected_and_counted() -> None:
    est = PoseEstimator("pose_frame", KIN, 0.01, max_speed_m_s=0.9, max_yaw_rate_rad_s=3.0,
                        jump_margin_m=0.01, jump_margin_rad=math.radians(2),
                        stale_after_ticks=8, max_age_s=0.05)
    assert est.on_pose_sample(0.0, 0.0, 0.0, 0.05, tick=0)
    assert not est.on_pose_sample(0.001, 0.0, 0.0, 6.5535, tick=1)
    assert not est.on_pose_sample(0.001, 0.0, 0.0, 0.0501, tick=2)
    assert est.ages_rejected == 2
    assert est.jumps_rejected == 0
    assert est.last_sample_tick == 0


def claim_age(rig: Rig, age_s: float) -> None:
    """Make the emulator's pose frames claim ``age_s`` (the samples stay as fresh as they
    are): the encoder the emulator already holds packs the age once, so its packed bytes are
    replaced by those of an encoder built for the new age."""
    pose = rig.emu._pose
    pose.age_s = age_s
    new = pose._build_encoder()
    cells = dict(zip(pose.update.__code__.co_freevars, pose.update.__closure__ or (),
                     strict=True))
    new_cells = dict(zip(new.__code__.co_freevars, new.__closure__ or (), strict=True))
    for name in ("age5", "age6", "age7"):
        cells[name].cell_contents = new_cells[name].cell_contents


@pytest.mark.parametrize("source", ["pose_frame", "both"])
def test_a_source_that_turns_old_while_running_is_a_pose_timeout(source: str) -> None:
    """The review's case: the pose frames keep coming but claim 6.55 s of age. With
    ``both`` they were carried forward over the clamped history and the estimate drifted
    from the truth without a fault."""
    cfg, tables = setup(source)
    rig = Rig(cfg, load_plant("default"), tables)
    try:
        fw = rig.fw
        fw.request_autostart()
        k = 0
        for k in range(300):
            rig.step(k)
        assert fw.sm.state == State.RUNNING
        claim_age(rig, 6.5535)
        for k in range(300, 400):
            rig.step(k)
        assert fw.sm.state == State.FAULT
        assert fw.sm.fault == Fault.POSE_TIMEOUT
        assert fw.est.ages_rejected > 0
    finally:
        rig.shutdown()


def test_old_poses_refuse_a_start() -> None:
    cfg, tables = setup("pose_frame")
    rig = Rig(cfg, load_plant("default", ["plant.pose_delay_s=0.2"]), tables)
    try:
        rig.fw.request_autostart()
        for k in range(200):
            rig.step(k)
        assert rig.fw.sm.state == State.IDLE
        assert rig.fw.est.ages_rejected > 0
    finally:
        rig.shutdown()
