"""The detector's user-facing errors, in a module of their own so that the command line can catch
them without importing torch (which takes seconds) for a mistake it can answer at once."""


class DatasetError(ValueError):
    """A file that is not a readable vision dataset; the message is one line for the user."""


class ModelFileError(ValueError):
    """A file that is not a loadable detector model; the message is one line for the user."""


class OutputError(ValueError):
    """An output path that cannot take what a command writes; the message is one line."""


def check_image_out(path) -> None:
    """Refuses, before any work, an image output that is a folder or that is not a PNG/JPEG path."""
    from pathlib import Path

    out = Path(path)
    if out.is_dir():
        raise OutputError(f"{out}: is a directory, expected an image file (e.g. {out / 'sheet.png'})")
    if out.suffix.lower() not in (".png", ".jpg", ".jpeg"):
        raise OutputError(f"{out}: expected a .png (or .jpg) file name, got '{out.suffix or 'no extension'}'")


__all__ = ["DatasetError", "ModelFileError", "OutputError", "check_image_out"]
