"""The one error type for bad user input, shared by every layer.

Raised before any work starts, with a message that names the file, the field and the allowed values.
The command line turns it into a one-line message and exit code 2; anything else is a bug.
"""


class InputError(ValueError):
    """Invalid user input (a task name, a CLI value, a study field, a dataset)."""
