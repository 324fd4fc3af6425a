"""The library's own exceptions: every bad input raises one of these, naming the file, field or value."""

from __future__ import annotations


class SenseExpoError(Exception):
    """Base class of every error the library raises on purpose."""


class MapNotFoundError(SenseExpoError, FileNotFoundError):
    """A map file (or a file a map refers to) does not exist."""


class MapFormatError(SenseExpoError, ValueError):
    """A map file exists but cannot be read as the format it claims (corrupt, malformed, missing a field)."""


class MapContentError(SenseExpoError, ValueError):
    """A map was read but is unusable: no free cell, empty coverage region, inconsistent sizes."""


class StartPoseError(SenseExpoError, ValueError):
    """A start pose lies off the map, inside a wall, or no free pose with the asked clearance exists."""


class ConfigError(SenseExpoError, ValueError):
    """A configuration field has a value outside its documented range."""


class ActionError(SenseExpoError, ValueError):
    """An environment action is NaN, infinite, out of range or of the wrong shape."""


class PredictorError(SenseExpoError, ValueError):
    """A predictor returned output of the wrong shape, dtype or range, or a checkpoint does not fit."""
