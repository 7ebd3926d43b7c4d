"""MuJoCo scene, physics, scenarios and the Gymnasium environment of wipcart (floor 1).

| module | what it holds |
|---|---|
| :mod:`~wipcart.envs.params` | every physical parameter: unit, default, admissible range, splits |
| :mod:`~wipcart.envs.model` | the MJCF scene written from the parameters (it owns the physics) |
| :mod:`~wipcart.envs.physics` | MuJoCo model + data: readings in the paper's coordinates, forces |
| :mod:`~wipcart.envs.disturbances` | force pulses: random bumps and the known test force |
| :mod:`~wipcart.envs.scenarios` | the registered scenarios and env ids |
| :mod:`~wipcart.envs.task` | reference, pulses per step, reward, safety events, episode end |
| :mod:`~wipcart.envs.sensors` | sensor noise and bias, action delay |
| :mod:`~wipcart.envs.env` | :class:`WipCartEnv`, the Gymnasium glue and the env's manual |
| :mod:`~wipcart.envs.rendering` | the side camera and force arrows |
| :mod:`~wipcart.envs.vector` | ``WipCartVectorEnv``: N worlds in one ``mujoco.batch`` |
| :mod:`~wipcart.envs.batch_physics` | the batched env's physics: states, models, readings |
| :mod:`~wipcart.envs.batch_sensing` | its IMU and observation over the worlds |
| :mod:`~wipcart.envs.batch_task` | its pulses, reference, delay, events and reward |
| :mod:`~wipcart.envs.vector_info` | its seeds, reset mask and info in Gymnasium's layout |

``WipCartEnv`` is imported on first use, so that ``wipcart.envs.params`` and
``wipcart.envs.scenarios`` load without MuJoCo or Gymnasium.
"""

from typing import Any

__all__ = ["WipCartEnv"]


def __getattr__(name: str) -> Any:
    if name == "WipCartEnv":
        from wipcart.envs.env import WipCartEnv

        return WipCartEnv
    raise AttributeError(f"module 'wipcart.envs' has no attribute {name!r}")
