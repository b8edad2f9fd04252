"""picker: vision-guided pick-and-place for a desktop Dynamixel arm with an eye-in-hand camera."""

__version__ = "0.1.0"
