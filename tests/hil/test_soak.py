"""The soak, short: what CI runs of ``python -m hil.soak --hours 1 --rate 1000``.

Four simulated minutes at 100 Hz with a fault every 5..60 s (about 10 s of wall time): the
robot stops whenever a fault needs it, every frame is accounted for, and the resident memory
sampled every 10 simulated seconds does not grow.
"""

from __future__ import annotations

import json
from functools import cache
from typing import Any

import pytest

from hil.soak import RSS_GROWTH_LIMIT_MB, _rss_growth, main, run_soak
from omr_fw.bake import bake
from omr_fw.config import load_config


@cache
def short_soak() -> dict[str, Any]:
    cfg = load_config(None, ["controller.rate_hz=100"])
    result = run_soak(cfg, bake(cfg), duration_s=240.0, seed=4, rss_every_s=10.0,
                      long_gap_share=0.0)
    return result.report


def test_the_robot_stops_whenever_a_fault_needs_it() -> None:
    r = short_soak()
    assert r["faults_injected"] >= 6
    assert r["stops_required"] >= 2
    assert r["stops_in_time"] == r["stops_required"]
    assert r["violations"] == 0, r["violation_examples"]
    assert r["unexpected_faults"] == 0, r["unexpected_fault_examples"]
    assert r["missions_started"] >= 2               # restarted after its faults
    assert r["ok"], r["failures"]


def test_every_frame_is_accounted_for() -> None:
    f = short_soak()["frames"]
    assert f["balanced"]
    assert f["firmware_sent"] == (f["on_bus_from_firmware"] - f["fault_added_tx"]
                                  + f["fault_dropped_tx"] + f["fault_held_tx"])
    assert f["emulator_sent"] + f["node_sent"] == (f["firmware_received"] + f["fault_dropped_rx"]
                                                   + f["firmware_unread"])
    assert f["on_bus_from_firmware"] + f["node_sent"] == (f["emulator_received"]
                                                          + f["emulator_unread"])


def test_resident_memory_does_not_grow() -> None:
    r = short_soak()
    assert r["rss"]["samples"] >= 20
    assert r["rss_growth_mb"] <= RSS_GROWTH_LIMIT_MB


def test_the_growth_check_sees_a_leak() -> None:
    """The RSS criterion can fail: a steady 1 MB per sample is caught."""
    samples = [(10.0 * i, 50.0 + i) for i in range(25)]
    growth, _ = _rss_growth(samples, 10.0)
    assert growth > RSS_GROWTH_LIMIT_MB
    flat = [(10.0 * i, 50.0 + (i % 2) * 0.5) for i in range(25)]
    assert _rss_growth(flat, 10.0)[0] <= 0.5


def test_the_command_prints_figures_and_one_json_line(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    assert main(["--minutes", "0.25", "--rate", "50", "--seed", "1"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[0].startswith("soak: 0.00417 h of simulated time at 50 Hz")
    report = json.loads(lines[-1])
    assert report["ok"]
    assert report["frames"]["balanced"]
    assert main(["--minutes", "-1"]) == 2
    assert "error: must be a positive duration, got -60 s, --hours/--minutes" in \
        capsys.readouterr().err


@pytest.mark.parametrize(("argv", "message"), [
    (["--hours", "1e9"], "error: must be at most 168 h of simulated time, got 1e+09 h"),
    (["--minutes", "10081"], "error: must be at most 168 h of simulated time"),
    (["--rate", "1e9"], "at most 10000 (controller.rate_hz), got '1000000000.0', --rate"),
    (["--rate", "0.5"], "at least 1 and at most 10000 (controller.rate_hz), got '0.5', --rate"),
])
def test_soak_length_and_rate_are_bounded(argv: list[str], message: str,
                                          monkeypatch: pytest.MonkeyPatch,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    import hil.soak
    import omr_fw.bake

    def started(*_args: Any, **_kwargs: Any) -> Any:
        raise AssertionError(f"{argv} was accepted")

    monkeypatch.setattr(omr_fw.bake, "bake", started)
    monkeypatch.setattr(hil.soak, "run_soak", started)
    assert main(["--minutes", "1", *argv] if argv[0] == "--rate" else argv) == 2
    assert message in capsys.readouterr().err
