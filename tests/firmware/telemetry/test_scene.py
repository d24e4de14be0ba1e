"""The scene's rate and the drawing's geometry (:mod:`omr_fw.telemetry.scene`).

The recordings read back in ``tests/system/test_sim_record.py`` (10 Hz: a scene every tick) and
``tests/firmware/commands/test_run_record.py`` (100 Hz: every 4th tick) check the messages.
"""

from __future__ import annotations

import pytest

from omr_fw.config import Config
from omr_fw.telemetry.scene import SCENE_RATE_HZ, Footprint, scene_every


@pytest.mark.parametrize(("rate_hz", "every"), [(10.0, 1), (25.0, 1), (26.0, 2), (50.0, 2),
                                                (100.0, 4), (200.0, 8), (1000.0, 40)])
def test_the_scene_goes_out_at_most_at_its_rate(rate_hz: float, every: int) -> None:
    assert scene_every(rate_hz) == every
    assert rate_hz / every <= SCENE_RATE_HZ or every == 1


def test_the_footprint_is_the_configured_robot() -> None:
    robot = Config().robot
    assert Footprint.of(Config()) == Footprint(robot.wheelbase_m, robot.track_width_m,
                                               robot.wheel_radius_m)
