"""The one exception type for a user's mistake (bad file, bad value, bad argument).

The command line turns an :class:`InputError` into one line on stderr and a non-zero exit
status, with no traceback; anything else is a bug and keeps its traceback.
"""


class InputError(ValueError):
    """Bad input from the user. The message names the file and/or field at fault."""
