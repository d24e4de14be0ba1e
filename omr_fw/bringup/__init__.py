"""Bring-up tools for real motor controllers (``omr-fw motors``): scan, spin test, identify.

Each tool is a procedure stepped once per loop tick by :class:`~omr_fw.bringup.driver.MotorDriver`
through the motor link of the configured protocol, so the same code runs on a real bus in real
time and against the emulators of ``hil/`` in lockstep.
"""
