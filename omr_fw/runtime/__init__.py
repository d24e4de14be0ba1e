"""On-target runtime: clocks, the state machine, the pose estimate, the loop shell, black box.

Nothing here imports the offline maths (trajectory, gains, bake) or the emulator (``hil``).
"""
