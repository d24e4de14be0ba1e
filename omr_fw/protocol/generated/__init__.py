"""Modules written by :mod:`omr_fw.protocol.codegen` and checked in; do not edit them by hand."""
