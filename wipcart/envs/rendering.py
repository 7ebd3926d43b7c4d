"""Frames of a scene from its side camera, with the external forces drawn as arrows."""

from __future__ import annotations

import numbers
import os

import mujoco
import numpy as np

from wipcart.core.checks import one_line
from wipcart.core.errors import RenderError
from wipcart.envs.physics import Physics

ARROW_M_PER_N = 0.005  # drawn length of a force arrow (0.5 m per 100 N)


class SceneRenderer:
    """An offscreen renderer (EGL or OSMesa when headless) of ``width`` x ``height`` pixels.

    It keeps its GL context across episodes and makes a new one only when the env
    compiles a new model.
    """

    def __init__(self, width: int, height: int) -> None:
        for name, value in (("render_width", width), ("render_height", height)):
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
                raise ValueError(f"{name} must be a whole number of pixels >= 1, got {value!r}")
        self.width, self.height = int(width), int(height)
        self._renderer: mujoco.Renderer | None = None
        self._model: mujoco.MjModel | None = None

    def render(self, physics: Physics) -> np.ndarray:
        """An RGB frame (H x W x 3, uint8) of ``physics`` now."""
        model = physics.model
        if self._renderer is None or self._model is not model:
            self.close()
            # The offscreen buffer is a visual option (no physics): grow it to the frame.
            frame = model.vis.global_
            frame.offwidth = max(frame.offwidth, self.width)
            frame.offheight = max(frame.offheight, self.height)
            try:
                self._renderer = mujoco.Renderer(model, self.height, self.width)
            except Exception as err:
                # PyOpenGL's and MuJoCo's own errors name a C function, not the setting to fix.
                backend = os.environ.get("MUJOCO_GL")
                raise RenderError(
                    f"cannot render a {self.width} x {self.height} frame with MUJOCO_GL="
                    f"{backend!r} ({type(err).__name__}: {one_line(err)}): a headless machine "
                    "needs MUJOCO_GL=egl (osmesa needs libosmesa installed, glfw a display), and "
                    "the frame must fit the GL driver's largest framebuffer (often 16384 a side)"
                ) from err
            self._model = model
        self._renderer.update_scene(physics.data, camera="side")
        scene = self._renderer.scene
        # External forces (the known test force, bumps) as red arrows ending where they act.
        for point, force in physics.pulse_points():
            if scene.ngeom >= scene.maxgeom:
                break
            tail = point - np.array([force * ARROW_M_PER_N, 0.0, 0.0])
            geom = scene.geoms[scene.ngeom]
            mujoco.mjv_initGeom(
                geom,
                mujoco.mjtGeom.mjGEOM_ARROW,
                np.zeros(3),
                np.zeros(3),
                np.zeros(9),
                np.array([0.9, 0.1, 0.1, 1.0], dtype=np.float32),
            )
            mujoco.mjv_connector(geom, mujoco.mjtGeom.mjGEOM_ARROW, 0.02, tail, point)
            scene.ngeom += 1
        return self._renderer.render()

    def close(self) -> None:
        """Release the GL context."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
            self._model = None
