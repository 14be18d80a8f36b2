"""Errors that carry a one-line message for the user."""


class NmesError(Exception):
    """Base class for errors reported to the user as one line (CLI exit status 2)."""


class ConfigError(NmesError, ValueError):
    """A configuration value is missing, unknown, of the wrong type or out of range.

    The message names the field and what is allowed, e.g.
    ``sim.dt_s: must be a positive multiple of sim.integration_step_s (got 0.0015)``.
    """

    def __init__(self, field: str, message: str):
        self.field = field
        self.message = message
        super().__init__(f"{field}: {message}" if field else message)

    def __reduce__(self):
        # Picklable with both arguments, so an error raised in a worker process (nmes
        # reproduce --jobs N, dask) reaches the user as the same one-line error.
        return (type(self), (self.field, self.message))


def warn(message: str) -> None:
    """One line on stderr for an option or value that is accepted but deserves notice."""
    import sys

    sys.stderr.write(f"nmes: warning: {message}\n")


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread the way Ctrl-C raises KeyboardInterrupt, so the
    same cleanup runs (CLI exit status 143)."""
