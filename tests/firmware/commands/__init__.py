"""Tests of omr_fw/commands/: one omr-fw sub-command each."""
