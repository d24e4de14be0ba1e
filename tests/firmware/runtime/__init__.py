"""Tests of omr_fw/runtime/: the tick and the parts it runs."""
