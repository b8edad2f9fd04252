"""The detector's typed errors; each names the file (and field) at fault."""

from __future__ import annotations

from picker.errors import ConfigError


class DatasetError(ConfigError):
    """A dataset (COCO JSON, Pascal VOC XML, an image) is missing, malformed or does not
    fit the model (a class the model does not have)."""


class ModelCardError(ConfigError):
    """Weights and their model card disagree (classes, input size), or either is missing."""
