"""Tests of hil/odrive/: the ODrive emulator."""
