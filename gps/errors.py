"""Errors the command line reports as one line with exit status 2."""


class UserError(Exception):
    """Bad input from the user: a path, a hyperparameter, an override, a checkpoint.

    The message is a complete one-line explanation naming the problem.
    """


class RunError(Exception):
    """A run could not go on: a simulator blow-up, NaN dynamics, no PD solution.

    Completed iterations stay on disk; the message names what failed and where.
    """
