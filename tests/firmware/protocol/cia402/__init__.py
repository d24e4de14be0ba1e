"""Tests of omr_fw/protocol/cia402/."""
