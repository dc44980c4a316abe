"""Errors that are the user's to fix: the CLI prints them without a traceback and exits non-zero."""


class UserError(Exception):
    """Bad input: the message names the file, the field and what is allowed."""
