"""Domain exceptions. The CLI turns any ProbrulError into one line on stderr and exit status 2."""


class ProbrulError(Exception):
    """Root of every error probrul raises on purpose; the message names the input and the fix."""


class DataError(ProbrulError):
    """Measured or simulated data that cannot be read: missing files, bad shapes, NaN/inf."""


class ConfigError(ProbrulError):
    """A task TOML, prior or argument that fails validation."""


class SimulationError(ProbrulError):
    """The dynamic model was asked for something it cannot simulate (bad units, non-finite output)."""


class CalibrationError(ProbrulError):
    """Sequential importance resampling failed, e.g. every particle weight collapsed."""


class OutputError(ProbrulError):
    """An output path that cannot be written: a read-only folder, a folder where a file is needed
    or a file where a folder is; raised before any work starts."""
