"""Tests of hil/commands/."""
