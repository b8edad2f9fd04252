"""The Dynamixel protocol as data: packets, control tables, servo maps. No I/O policy:
both the driver (``picker.hardware``) and the emulator (``picker.sim``) build on it."""
