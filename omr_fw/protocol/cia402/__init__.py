"""The CANopen CiA 402 backend of the motor link (profile velocity mode)."""
