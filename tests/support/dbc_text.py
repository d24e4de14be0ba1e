"""DBC text edited for the tests that feed the firmware a DBC with a message missing."""

from __future__ import annotations

import re


def without_message(text: str, frame_id: int) -> str:
    """The DBC text with message ``frame_id`` and every line about it removed."""
    out = []
    skipping = False
    for line in text.splitlines():
        if line.startswith("BO_ "):
            skipping = line.startswith(f"BO_ {frame_id} ")
        elif not line.startswith(" SG_"):
            skipping = False
        if skipping or re.search(rf"\b(BO_|SG_) {frame_id}\b", line) or re.match(
                rf"VAL_ {frame_id} ", line):
            continue
        out.append(line)
    return "\n".join(out) + "\n"
