"""The one error type every reader raises on bad input."""


class DataError(ValueError):
    """Bad input data: the message names the file (and record or frame) and what was expected."""
