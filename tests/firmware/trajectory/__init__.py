"""Tests of omr_fw/trajectory/: path, heading, timing, reference."""
