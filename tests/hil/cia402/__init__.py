"""Tests of hil/cia402/."""
