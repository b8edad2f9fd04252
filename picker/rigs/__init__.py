"""Rigs: the simulated, hardware-in-the-loop and real backends behind the Rig protocol."""
