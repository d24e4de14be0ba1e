"""An emulated set of ODrive axes speaking CAN Simple, independent of the firmware's backend."""
