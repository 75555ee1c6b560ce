"""The exceptions of vsasfm, in one leaf module (it imports nothing of vsasfm).

Every layer raises and matches these by type, never by message text:

- :class:`ConfigError` (a ``ValueError``): an invalid configuration; the message names the
  key and the allowed values. The command line turns it into exit code 2.
- :class:`SensingError`: the sensor cannot start (no dots, or the wrong number, in the
  first image).
- :class:`FeatureLost`: a tracked feature is lost during a run (image sensing); the
  simulator ends the run with ``end_reason = "feature_lost"``.
- :class:`NumericalFault` (a ``FloatingPointError``): a numerical fault of the loop (a
  non-finite command, state or input); the simulator ends the run with
  ``end_reason = "numerical_fault"``.
- :class:`OutputError`: an output could not be written (a full disk, a quota); the old
  output is left in place (:mod:`vsasfm.outdir`). The command line: one line, exit 1.
"""

from __future__ import annotations


class ConfigError(ValueError):
    """Invalid configuration; the message names the key and the allowed values."""


class SensingError(RuntimeError):
    """The sensor cannot start (e.g. no dots, or the wrong number, in the first image)."""


class FeatureLost(Exception):
    """A tracked feature was lost at camera frame ``frame`` (image sensing)."""

    def __init__(self, frame: int, reason: str) -> None:
        super().__init__(reason)
        self.frame = frame
        self.reason = reason


class NumericalFault(FloatingPointError):
    """A non-finite value in the loop (command, configuration, features or depths)."""


class OutputError(RuntimeError):
    """An output folder could not be written; the message names it and says what is left."""


__all__ = ["ConfigError", "FeatureLost", "NumericalFault", "OutputError", "SensingError"]
