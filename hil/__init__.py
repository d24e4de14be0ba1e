"""Emulator of what sits on the other side of the bus: motors, robot, pose source.

An independent model of the plant: it shares only the DBC file and the robot's physical
parameters with the firmware, never its kinematics, codec or E2E code.
"""
