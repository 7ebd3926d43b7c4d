"""The error type for bad user input that the command line reports with exit code 2."""


class UsageError(ValueError):
    """Bad input from the user (unknown id or name, unreadable file, impossible count).

    The message says what is wrong and how to fix it; ``wipcart`` prints it
    without a traceback and exits with code 2.
    """
