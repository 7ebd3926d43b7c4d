"""The error type for bad user input that the command line reports with exit code 2."""


class UsageError(ValueError):
    """Bad input from the user (unknown id or name, unreadable file, impossible count).

    The message says what is wrong and how to fix it; ``wipcart`` prints it
    without a traceback and exits with code 2.
    """


class RenderError(RuntimeError, UsageError):
    """A frame that cannot be rendered (no GL context, or larger than the driver's buffer).

    A ``RuntimeError`` to the env's users, as other Gymnasium envs raise; to ``wipcart`` it is
    bad input (``MUJOCO_GL``, ``--width``): one line, exit code 2.
    """


# Third-party modules of the optional extras, and the extra that brings each.
EXTRA_OF_MODULE = {
    "torch": "train",
    "stable_baselines3": "train",
    "sb3_contrib": "train",
    "ray": "sweep",
    "optuna": "tune",
}


def install_hint(extra: str) -> str:
    """How to install ``extra``: from a clone, with the constraints that keep the CPU torch
    (a plain ``pip install 'wipcart[train]'`` pulls a several-GB CUDA build)."""
    return f"""pip install -c constraints.txt -e ".[{extra}]" (in the wipcart clone)"""
