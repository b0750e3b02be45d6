"""The one exception type of the bag layer: its message is a complete one-line explanation."""


class BagError(Exception):
    """A bag cannot be read, written or recovered; ``str(exc)`` is meant for the user."""
