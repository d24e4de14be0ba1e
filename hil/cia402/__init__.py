"""An emulated CANopen CiA 402 drive bus, independent of the firmware's cia402 backend."""
