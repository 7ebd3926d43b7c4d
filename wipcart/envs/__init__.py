"""MuJoCo scene, physics, scenarios and the Gymnasium environment of wipcart."""

from wipcart.envs.scenarios import SCENARIOS, Scenario
from wipcart.envs.wipcart_env import OBSERVATION_NAMES, WipCartEnv

__all__ = ["OBSERVATION_NAMES", "SCENARIOS", "Scenario", "WipCartEnv"]
