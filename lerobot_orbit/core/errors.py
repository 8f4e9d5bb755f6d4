"""The error type for bad input a user can fix from the command line."""


class OrbitInputError(ValueError):
    """Bad input (a flag, a dataset feature): the CLIs print it as `error: ...`, with no traceback."""
