"""The paper's controller: linear model, LQR, disturbance observers, feedforward, detector.

Controllers take observation arrays and return torques; nothing here imports Gymnasium.
``make(name, env)`` builds one of :data:`VARIANTS` for an env's nominal parameters.
"""

from wipcart.baselines.controllers import VARIANTS, PaperController, make
from wipcart.baselines.linear_model import LinearModel

__all__ = ["VARIANTS", "LinearModel", "PaperController", "make"]
