"""Tests of omr_fw/protocol/: the DBC, codecs, E2E, receivers, motor link."""
