"""The tick: six named stages in the order the module docstring gives, one fault arbiter.

The arbiter's ranking is the fault policy of the whole firmware: the first fault found is the
one reported, so its order is pinned here fault by fault. The stage order is read from the code
of ``Firmware.tick`` itself and compared with the module docstring, so neither can drift from
the other.
"""

from __future__ import annotations

import ast
import inspect
import re
import textwrap

import pytest

from omr_fw.runtime import firmware
from omr_fw.runtime.firmware import Firmware
from omr_fw.runtime.states import Fault, FaultEvidence, rank_faults

#: The fault reported with evidence of everything, then after clearing each field in turn
#: (field, its all-clear value): the ranking, highest first.
RANKING = (
    (Fault.OVERRUN, "stalled", False),
    (Fault.POSE_JUMP, "pose_jumped", False),        # the pose is still stale: a timeout
    (Fault.POSE_TIMEOUT, "pose_fresh", True),
    (Fault.FEEDBACK_TIMEOUT, "feedback_fresh", True),
    (Fault.SEND_ERROR, "send_failing", False),
    (Fault.BAD_FRAMES, "foreign_own_id", False),
    (Fault.MOTOR_FAULT, "motors_disabled_while_driving", False),
    (Fault.MOTOR_RUNAWAY, "motor_runaway", False),
    (Fault.MOTOR_FAULT, "motor_stuck", False),
    (Fault.WHEEL_SLIP, "wheel_slip", False),
    (Fault.HOST_TIMEOUT, "host_silent", False),
)


def all_evidence() -> FaultEvidence:
    """Evidence of every fault at once (a pose source in use, its samples jumping)."""
    ev = FaultEvidence()
    ev.pose_needed = True
    for _fault, name, clear in RANKING:
        setattr(ev, name, not clear)
    return ev


def test_no_evidence_is_no_fault() -> None:
    ev = FaultEvidence()
    ev.pose_needed = True
    assert rank_faults(ev) == Fault.NONE


def test_the_arbiter_reports_the_highest_ranked_fault_and_the_next_when_it_clears() -> None:
    ev = all_evidence()
    for fault, name, clear in RANKING:
        assert rank_faults(ev) == fault, name
        setattr(ev, name, clear)
    assert rank_faults(ev) == Fault.NONE


@pytest.mark.parametrize("jumped", [False, True])
def test_a_stale_pose_is_no_fault_where_no_pose_is_needed(jumped: bool) -> None:
    ev = FaultEvidence()
    ev.pose_fresh = False
    ev.pose_jumped = jumped
    assert rank_faults(ev) == Fault.NONE
    ev.pose_needed = True
    assert rank_faults(ev) == (Fault.POSE_JUMP if jumped else Fault.POSE_TIMEOUT)


def test_tick_runs_the_named_stages_in_the_docstring_order() -> None:
    tree = ast.parse(textwrap.dedent(inspect.getsource(Firmware.tick)))
    called = [node.func.attr for node in ast.walk(tree)
              if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)]
    stages = ["sense", "judge", "decide", "act", "publish", "record"]
    assert called == [f"_{s}" for s in stages]
    doc = firmware.__doc__ or ""
    listed = re.findall(r"^\d\. \*\*(\w+)\*\* \(:meth:`~Firmware\._(\w+)`\)", doc, re.M)
    assert listed == [(s, s) for s in stages]
