"""Tests of omr_fw/telemetry/: recordings, the live view, the scene."""
