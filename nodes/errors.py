"""The one error type of kagura's domain modules."""


class InputError(ValueError):
    """Bad user input: the message names the file, line or frame and what is wrong."""
