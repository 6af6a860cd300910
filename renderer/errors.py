"""The project's error types.  Every failure a user can cause is one of these,
with a message that names the file, node or field at fault."""


class NeucompError(Exception):
    """Base of all errors that are reported to the user as one clear message."""


class InputError(NeucompError):
    """A file or value given by the user cannot be used (unreadable, corrupt,
    too large, out of range)."""


class NotBuiltError(NeucompError):
    """A part of the product that does not exist yet."""
