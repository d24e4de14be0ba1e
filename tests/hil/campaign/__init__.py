"""Tests of hil/campaign/."""
