"""Errors shared by every command."""


class UserError(Exception):
    """A problem with the user's input: printed as one clear message, without a traceback."""


class Interrupted(KeyboardInterrupt):
    """A command stopped by SIGINT or SIGTERM after saving what a ``--resume`` needs; the CLI
    prints the message and exits with ``128 + signum`` (130, 143), as a shell reports it."""

    def __init__(self, message: str, signum: int) -> None:
        super().__init__(message)
        self.signum = signum
