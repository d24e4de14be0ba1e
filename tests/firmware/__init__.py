"""Tests of omr_fw/, in the same folders as the modules they test."""
