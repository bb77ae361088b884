"""Errors a user can act on, and the reading of a user's text file that turns its failures into
them."""

from pathlib import Path


class UserError(Exception):
    """A mistake in the user's input (scene, command line, geometry).

    The message names the field, the value given and what to do instead. The command line prints it
    without a traceback and exits with code 2.
    """


class RunInterrupted(Exception):
    """A run ended by SIGINT or SIGTERM at a block boundary, its checkpoint written there.

    The message says where it stopped and how to continue; the command line prints it without a
    traceback and exits with code 130.
    """


def read_user_text(path, what, encoding_fix, read_fix=None):
    """The text of a user's file, UTF-8; a file that is not UTF-8 or cannot be read is a
    :class:`UserError` naming ``what`` and the path, with ``encoding_fix`` (and ``read_fix``,
    where given) saying what to do."""
    try:
        return Path(path).read_bytes().decode("utf-8")
    except UnicodeDecodeError as err:
        raise UserError(f"{what} {str(path)!r} is not UTF-8 text (byte {err.start}: "
                        f"{err.reason}); {encoding_fix}") from None
    except OSError as err:
        raise UserError(f"{what} {str(path)!r} cannot be read ({err.strerror or err})"
                        + (f"; {read_fix}" if read_fix else "")) from None
