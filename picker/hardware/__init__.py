"""Real devices: the Dynamixel arm over dynamixel-sdk (bus, scan, safe start, the arm).

The public names, one import away::

    from picker.hardware import DynamixelArm, DynamixelBus, ServoBusError, scan_bus
"""

from picker.hardware.arm import DynamixelArm
from picker.hardware.bus import BusStats, DynamixelBus, Reply, ServoBusError, ServoSetupError
from picker.hardware.ports import (
    PortBusyError,
    PortNotFoundError,
    PortOpenError,
    list_serial_ports,
)
from picker.hardware.scan import FoundServo, scan_bus

__all__ = [
    "BusStats",
    "DynamixelArm",
    "DynamixelBus",
    "FoundServo",
    "PortBusyError",
    "PortNotFoundError",
    "PortOpenError",
    "Reply",
    "ServoBusError",
    "ServoSetupError",
    "list_serial_ports",
    "scan_bus",
]
