"""User-facing errors.

Every error that a user can fix (bad file, bad parameter, unstable setting) is raised
as a :class:`LbdemError` (or a subclass) whose message is one line naming the file or
parameter and saying what to do.  The command line prints that line and exits non-zero
without a traceback (``lbdem --debug`` shows it).
"""


class LbdemError(Exception):
    """An error caused by the input or the parameters, with a one-line message."""


class InputError(LbdemError):
    """Unreadable, inconsistent or unsuitable input data."""


class ParameterError(LbdemError):
    """A parameter outside its valid or stable range."""


class StabilityError(LbdemError):
    """A simulation became unstable (NaN/Inf, energy growth); no result is reported."""
