"""Tests of omr_fw/protocol/odrive/: the ODrive CAN Simple backend."""
