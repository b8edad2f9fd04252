"""pyserial's handler module for ``emu://N`` URLs (see :mod:`picker.sim.servo_bus.local`)."""

from picker.sim.servo_bus.local import LocalSerial as Serial

__all__ = ["Serial"]
