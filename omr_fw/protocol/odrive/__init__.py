"""ODrive CAN Simple: the DBC source, the frame layouts derived from it, the motor-link backend."""
