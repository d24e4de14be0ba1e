"""Checks of the repository itself: docs, deploy files, versions, lint, layering."""
