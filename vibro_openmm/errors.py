"""Errors a user can act on."""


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
