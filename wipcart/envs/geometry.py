"""The scene's geometry: the ground's profile, the cart's layout, and whether a scene can start.

:mod:`~wipcart.envs.model` builds the MJCF from these; :mod:`~wipcart.envs.physics`
reads the slope at the wheel's contact from :class:`GroundProfile`; the env refuses,
at ``make`` and ``reset``, a scene whose wheels would start inside the ramp
(:func:`check_scene`).
"""

from __future__ import annotations

import bisect
import itertools
import math
from collections.abc import Mapping

CART_WHEEL_RADIUS_M = 0.05
CART_LENGTH_M = 0.6  # between the cart's wheel axles
CART_WHEEL_MASS_FRACTION = 0.02  # of cart_mass_kg, per wheel
CART_COG_HEIGHT_M = 0.15  # above the cart's axles
CART_HANDLE_TO_AXLE_M = 0.08  # the handle's post stands this far behind the rear axle
FILLET_RADIUS_M = 1.5  # rounding of the ramp's foot and top edge
FILLET_SEGMENTS = 8
TOP_LENGTH_M = 20.0


def ground_polyline(params: Mapping[str, float]) -> list[tuple[float, float]]:
    """Vertices ``(x, z)`` (m) of the ground surface from the foot of the ramp to its far end.

    Left of the first vertex the ground is the plane z = 0. The ramp's straight
    face would meet the plane at ``ramp_start_m``; its foot and top edge are
    rounded with radius :data:`FILLET_RADIUS_M` (as chords of the arc), so that a
    wheel rolling on does not take a kink: with sharp corners the impact read as
    a 15-23 N m bump to the collision detector.
    """
    alpha = math.radians(params["ramp_slope_deg"])
    x_foot = params["ramp_start_m"]
    length = params["ramp_length_m"]
    x_top, z_top = x_foot + length * math.cos(alpha), length * math.sin(alpha)
    r = FILLET_RADIUS_M
    t = r * math.tan(alpha / 2)  # tangent length from a corner to the arc's ends
    foot = [
        (x_foot - t + r * math.sin(a), r - r * math.cos(a))
        for a in (alpha * i / FILLET_SEGMENTS for i in range(FILLET_SEGMENTS + 1))
    ]
    top = [
        (x_top + t - r * math.sin(a), z_top - r + r * math.cos(a))
        for a in (
            alpha * (FILLET_SEGMENTS - i) / FILLET_SEGMENTS for i in range(FILLET_SEGMENTS + 1)
        )
    ]
    return [*foot, *top, (x_top + t + TOP_LENGTH_M, z_top)]


class GroundProfile:
    """The ground's surface in the sagittal plane: the plane z = 0, then (with a ramp) the
    polyline of :func:`ground_polyline`. ``params`` None means flat ground everywhere."""

    def __init__(self, params: Mapping[str, float] | None) -> None:
        pts = [(-1e6, 0.0), *ground_polyline(params)] if params is not None else []
        # Per segment: start point, unit direction, length, slope (rad).
        self._segments = [
            (ax, az, (bx - ax) / n, (bz - az) / n, n, math.atan2(bz - az, bx - ax))
            for (ax, az), (bx, bz) in itertools.pairwise(pts)
            if (n := math.hypot(bx - ax, bz - az)) > 0
        ]
        self._starts = [seg[0] for seg in self._segments]
        self._corners = [seg[0] for seg in self._segments[1:]]  # x of the inner vertices

    def height(self, x: float) -> float:
        """Ground height (m) at horizontal position ``x`` (m)."""
        if not self._segments:
            return 0.0
        ax, az, ux, uz, _, _ = self._segments[max(0, bisect.bisect_right(self._starts, x) - 1)]
        return az + (x - ax) * uz / ux

    def _nearest(self, x: float, z: float) -> tuple[float, float]:
        """``(distance m, slope rad)`` of the surface point nearest ``(x, z)``."""
        if not self._segments:
            return abs(z), 0.0
        k = bisect.bisect_right(self._starts, x) - 1
        best, slope = math.inf, 0.0
        for ax, az, ux, uz, length, angle in self._segments[max(0, k - 2) : k + 3]:
            t = (x - ax) * ux + (z - az) * uz
            # min(length, max(0.0, t)) without two calls: near a vertex this runs every step.
            if not t > 0.0:
                t = 0.0
            elif not t < length:
                t = length
            dx, dz = x - (ax + t * ux), z - (az + t * uz)
            dist = dx * dx + dz * dz
            if dist < best:
                best = dist
                slope = angle if 0.0 < t < length else math.atan2(-dx, dz)
        return math.sqrt(best), slope

    def slope_at_contact(self, x: float, z: float, radius: float = 0.5) -> float:
        """Slope (rad, uphill positive) where a wheel with its axle at ``(x, z)`` touches the
        ground (``x``, ``z`` in m): the surface point nearest the axle; at a vertex, the normal
        through it. Farther than ``radius`` (m) from every vertex, that is the segment below
        the axle."""
        if not self._segments:
            return 0.0
        i = bisect.bisect_right(self._corners, x)
        near = (i > 0 and x - self._corners[i - 1] < radius) or (
            i < len(self._corners) and self._corners[i] - x < radius
        )
        return self._nearest(x, z)[1] if near else self._segments[i][5]

    def clearance(self, x: float, z: float, radius: float) -> float:
        """Gap (m) between a wheel of ``radius`` (m) with its axle at ``(x, z)`` (m) and the ground;
        negative when the ground cuts into the wheel (or its axle is below the ground)."""
        dist = self._nearest(x, z)[0]
        return -dist - radius if z < self.height(x) else dist - radius


START_CLEARANCE_M = 0.002  # how far the ground may cut into a wheel at the start


def check_scene(params: Mapping[str, float], *, with_cart: bool, with_ramp: bool) -> None:
    """Raise ``ValueError`` naming the fix if the scene cannot start: every wheel (robot,
    cart) on the flat ground before the ramp, the cart clear of the robot."""
    r_w = params["wheel_radius_m"]
    ground = GroundProfile(params if with_ramp and params["ramp_slope_deg"] > 0 else None)
    wheels = [("the robot's wheel", 0.0, r_w)]
    if with_cart:
        x_rear = params["grip_reach_m"] + CART_HANDLE_TO_AXLE_M
        if x_rear - CART_WHEEL_RADIUS_M < r_w:
            raise ValueError(
                f"grip_reach_m={params['grip_reach_m']} m puts the cart's rear wheel inside the "
                f"robot's wheel; it must be at least "
                f"{r_w + CART_WHEEL_RADIUS_M - CART_HANDLE_TO_AXLE_M:.3f} m"
            )
        wheels += [
            ("the cart's rear wheel", x_rear, CART_WHEEL_RADIUS_M),
            ("the cart's front wheel", x_rear + CART_LENGTH_M, CART_WHEEL_RADIUS_M),
        ]
    inside = [what for what, x, r in wheels if ground.clearance(x, r, r) < -START_CLEARANCE_M]
    if inside:
        alpha = math.radians(params["ramp_slope_deg"])
        needed = max(x + r for _, x, r in wheels) + FILLET_RADIUS_M * math.tan(alpha / 2)
        raise ValueError(
            f"{' and '.join(inside)} would start inside the ramp (ramp_start_m = "
            f"{params['ramp_start_m']} m); the ramp must start ahead of every wheel: set "
            f"ramp_start_m >= {needed:.2f} m" + (" or shorten grip_reach_m" if with_cart else "")
        )
