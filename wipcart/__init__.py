"""wipcart: a wheeled inverted pendulum pushing and pulling a cart, as Gymnasium environments.

Importing ``wipcart`` registers the env ids ``wipcart/<Scenario>-v1`` (see
:data:`ENV_IDS`) when Gymnasium is installed; ``gym.make("wipcart:wipcart/PushCartRamp-v1")``
works without the import. The controllers (:mod:`wipcart.baselines`) need neither
Gymnasium nor MuJoCo.
"""

from __future__ import annotations

import os
import sys

# MuJoCo picks its OpenGL backend when it is first imported; without a display
# the default (GLFW) cannot render, while EGL works headless with Mesa.
if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from wipcart.core.version import __version__
from wipcart.envs.scenarios import ENV_IDS, register_envs

try:
    import gymnasium  # noqa: F401 - only to know whether registration is possible
except ImportError:  # a controller-only install (wipcart.baselines on a robot)
    pass
else:
    register_envs()

__all__ = ["ENV_IDS", "__version__"]
