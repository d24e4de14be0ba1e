"""Tests of bench/: each benchmark still runs (no speed is asserted)."""
