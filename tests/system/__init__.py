"""Firmware and emulator together: SIL runs, real buses and processes, both sides."""
