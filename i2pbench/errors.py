"""The domain errors of i2pbench: every error that describes bad input (a file, a setting, a name) rather
than a bug derives from `I2PBenchError`.

The command line prints such an error as one line naming the file, sample or key at fault and exits with
`exit_code`; any other exception is a bug and keeps its full traceback. The `ValueError`/`RuntimeError`
second bases keep `except ValueError` in callers' code working.
"""

from __future__ import annotations


class I2PBenchError(Exception):
    """Bad input the user can fix; the message names the file, sample or key at fault."""

    exit_code = 1


class ConfigError(I2PBenchError, ValueError):
    """A setting does not fit its dataclass or range; the message names the source and key."""

    exit_code = 2


class ProtocolError(ConfigError):
    """A protocol file is missing, malformed or inconsistent; the message names the file and key."""


class RunConfigError(ConfigError):
    """The RUN directory holds results of another configuration (rerun with --overwrite to replace them)."""


class FormatError(I2PBenchError, ValueError):
    """A part or a sample does not follow the I2P sample format; the message names the file and sample."""


class DataError(FormatError):
    """A sample's ground truth cannot be scored (a non-rigid or non-finite GT pose): the data is at fault,
    not the method; the message names the sample."""


class ConversionError(I2PBenchError, RuntimeError):
    """A conversion cannot go on (bad layout, or a bad frame under `--strict`); the message names the file."""


class NotFoundError(I2PBenchError, FileNotFoundError):
    """A file, folder, sample or RUN the user named does not exist; the message names it."""


class PluginError(I2PBenchError, LookupError):
    """A plug-in name (method, dataset, segmenter, synthetic layout) cannot be resolved, or resolves to
    something that is not a valid plug-in; the message lists the known names."""


class PredictionsError(I2PBenchError, ValueError):
    """A predictions file does not follow the format; the message names the file, column or sample."""


class RunFormatError(I2PBenchError, ValueError):
    """A RUN directory lacks a file, key or column a command needs; the message names it."""
