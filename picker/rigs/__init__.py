"""Rigs: the simulated, hardware-in-the-loop and real backends behind the Rig protocol.

A rig file (``rigs/NAME/rig.toml``) is read by :mod:`picker.rigs.spec`, its files checked
against each other by :mod:`picker.rigs.checks` and the rig built by
:func:`picker.rigs.open.open_rig`, which calls the backends' own builders
(:mod:`picker.rigs.sim`, :mod:`picker.rigs.hil`, :mod:`picker.rigs.real`).
"""
