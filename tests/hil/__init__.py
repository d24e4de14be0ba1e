"""Tests of hil/, the emulator side, in the same folders as the modules they test."""
