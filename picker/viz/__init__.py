"""Visualisation: rerun logging and PNG plots."""
