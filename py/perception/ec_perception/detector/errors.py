"""The detector's user-facing errors, in a module of their own so that the command line can catch
them without importing torch (which takes seconds) for a mistake it can answer at once."""


class DatasetError(ValueError):
    """A file that is not a readable vision dataset; the message is one line for the user."""


class ModelFileError(ValueError):
    """A file that is not a loadable detector model; the message is one line for the user."""


__all__ = ["DatasetError", "ModelFileError"]
