"""The one exception type for bad input, shared by every package of the testbed."""


class InputError(ValueError):
    """Bad user input: says what is wrong, where (file, key path) and what is allowed.

    The CLI prints the message on one line and exits with status 2; no traceback.
    """
