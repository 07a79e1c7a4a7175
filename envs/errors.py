"""Errors shared by every command."""


class UserError(Exception):
    """A problem with the user's input: printed as one clear message, without a traceback."""
