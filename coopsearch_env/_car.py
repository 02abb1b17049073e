"""What the scripted policies know of the car and the area, vectorised with numpy.

* :class:`CarModel`: the kinematic car's exact arcs (the closed form of ``rust/core/src/
  dynamics.rs``), many poses times many controls times many instants at once, and the
  "safe circle" test that keeps a car without reverse gear out of the walls.
* :class:`Clearance`: a lower bound of the distance to the nearest wall or obstacle.
* :class:`ControlEncoder`: physical controls ``(v, phi)`` to actions of any ``action_mode``.
* :func:`poses_from_observations`: the agents' poses from the ``own_pose`` parts.

Why the safe circle: the speed is never negative, and a car stopped by a wall while facing
it can never leave it (every forward arc enters the wall again). A pose is *safe* when one of
its two full-lock circles is free: the car can then always circle there, so a policy that only
ever steps from safe pose to safe pose never touches a wall.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray

from coopsearch_env.actions import primitive_controls

__all__ = ["CarModel", "Clearance", "ControlEncoder", "poses_from_observations"]

#: Below this yaw rate (rad/s) an arc is a straight line (as in the core).
_STRAIGHT_YAW_RATE = 1e-9

FloatArray = NDArray[np.float64]


class Clearance:
    """Distance to the nearest wall or obstacle, from below (exact for walls and circles).

    For a convex polygon the largest signed distance to the half-planes of its edges is used:
    it never exceeds the true distance, so "clearance > margin" is a safe test.

    Args:
        width: the area's width (m).
        height: the area's height (m).
        obstacles: obstacle dicts as in the config (``circle``, ``rect``, convex ``polygon``).
    """

    def __init__(
        self, width: float, height: float, obstacles: Sequence[Mapping[str, Any]] = ()
    ) -> None:
        self.width = float(width)
        self.height = float(height)
        circles = [o for o in obstacles if o.get("type") == "circle"]
        self._centres = np.array([o["center"] for o in circles], dtype=np.float64).reshape(-1, 2)
        self._radii = np.array([o["radius"] for o in circles], dtype=np.float64)
        polygons = [_polygon_vertices(o) for o in obstacles if o.get("type") in ("rect", "polygon")]
        self._normals, self._offsets = _half_planes(polygons)

    def __call__(self, points: FloatArray) -> FloatArray:
        """Clearance of every point of ``points`` (shape ``(..., 2)``); <= 0 inside a wall or
        obstacle."""
        x, y = points[..., 0], points[..., 1]
        out = np.minimum(np.minimum(x, self.width - x), np.minimum(y, self.height - y))
        if len(self._radii):
            gaps = points[..., None, :] - self._centres
            circles = np.sqrt((gaps**2).sum(-1)) - self._radii
            out = np.minimum(out, circles.min(-1))
        if len(self._offsets):
            # (..., polygon, edge): signed distance to each edge's half-plane
            signed = np.einsum("...d,ped->...pe", points, self._normals) - self._offsets
            out = np.minimum(out, signed.max(-1).min(-1))
        return out


def _polygon_vertices(obstacle: Mapping[str, Any]) -> FloatArray:
    if obstacle["type"] == "rect":
        (x0, y0), (x1, y1) = obstacle["min"], obstacle["max"]
        return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]], dtype=np.float64)
    return np.asarray(obstacle["vertices"], dtype=np.float64)


def _half_planes(polygons: list[FloatArray]) -> tuple[FloatArray, FloatArray]:
    """Outward unit normals ``(P, E, 2)`` and offsets ``(P, E)`` of the polygons' edges.

    Polygons with fewer edges repeat their last edge (a repeated half-plane changes no max).
    """
    if not polygons:
        return np.zeros((0, 1, 2)), np.zeros((0, 1))
    most = max(len(p) for p in polygons)
    normals = np.zeros((len(polygons), most, 2))
    offsets = np.zeros((len(polygons), most))
    for k, vertices in enumerate(polygons):
        x, y = vertices[:, 0], vertices[:, 1]
        counter_clockwise = (x * np.roll(y, -1) - np.roll(x, -1) * y).sum() > 0
        edges = np.roll(vertices, -1, axis=0) - vertices
        outward = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
        if not counter_clockwise:
            outward = -outward
        outward /= np.linalg.norm(outward, axis=1, keepdims=True)
        shift = (outward * vertices).sum(1)
        pad = most - len(vertices)
        normals[k] = np.vstack([outward, np.repeat(outward[-1:], pad, axis=0)])
        offsets[k] = np.concatenate([shift, np.repeat(shift[-1:], pad)])
    return normals, offsets


class CarModel:
    """The kinematic car (``x' = v cos theta``, ``y' = v sin theta``, ``theta' = v tan(phi) /
    L``) with exact constant-control arcs.

    Args:
        wheelbase: ``L`` (m).
        phi_max: the steering limit (rad); sets the full-lock turning radius ``L / tan(phi_max)``.
        clearance: the area the car drives in.
        margin: the room (m) the safe circle keeps from walls and obstacles.
    """

    def __init__(
        self, wheelbase: float, phi_max: float, clearance: Clearance, margin: float = 1.0
    ) -> None:
        self.wheelbase = float(wheelbase)
        self.phi_max = float(phi_max)
        self.turn_radius = self.wheelbase / max(np.tan(self.phi_max), 1e-9)
        self.clearance = clearance
        self.margin = float(margin)

    def arcs(self, poses: FloatArray, controls: FloatArray, times: FloatArray) -> FloatArray:
        """Poses along constant-control arcs.

        Args:
            poses: ``(n, 3)`` start poses ``x, y, theta``.
            controls: ``(n, K, 2)`` or ``(K, 2)`` controls ``v, phi`` per start pose.
            times: ``(T,)`` instants (s) after the start.

        Returns:
            ``(n, K, T, 3)`` poses (headings not wrapped).
        """
        controls = np.broadcast_to(controls, (len(poses), *controls.shape[-2:]))
        x0, y0, th0 = (poses[:, i, None, None] for i in range(3))
        v = controls[..., 0, None]
        omega = v * np.tan(controls[..., 1, None]) / self.wheelbase
        t = np.asarray(times, dtype=np.float64)
        theta = th0 + omega * t
        straight = np.abs(omega) < _STRAIGHT_YAW_RATE
        safe_omega = np.where(straight, 1.0, omega)
        radius = v / safe_omega
        sin0, cos0 = np.sin(th0), np.cos(th0)
        x = np.where(straight, x0 + v * t * cos0, x0 + radius * (np.sin(theta) - sin0))
        y = np.where(straight, y0 + v * t * sin0, y0 - radius * (np.cos(theta) - cos0))
        return np.stack(np.broadcast_arrays(x, y, theta), axis=-1)

    def circle_room(self, poses: FloatArray) -> FloatArray:
        """How much room (m) the freer of the two full-lock circles of each pose keeps from
        walls and obstacles (``poses`` shape ``(..., 3)``); the pose is safe when it is at
        least :attr:`margin`."""
        r = self.turn_radius
        theta = poses[..., 2]
        side = np.stack([-np.sin(theta), np.cos(theta)], axis=-1) * r
        left = self.clearance(poses[..., :2] + side)
        right = self.clearance(poses[..., :2] - side)
        room: FloatArray = np.maximum(left, right) - r
        return room

    def is_safe(self, poses: FloatArray) -> NDArray[np.bool_]:
        """Whether each pose can circle forever without touching a wall or obstacle."""
        return self.circle_room(poses) >= self.margin


class ControlEncoder:
    """Physical controls to actions of the env's action space.

    ``"hybrid"`` (Box of 3): the scaled controls and ``a[2] = -1`` (never the planner);
    ``"control"`` (Box of 2): the scaled controls; ``"discrete"``: the nearest control
    primitive (in speed / ``v_max``, steering / ``phi_max``), never the planner action.

    Args:
        space: the agent's action space.
        v_min: the config's slowest speed (m/s).
        v_max: the config's fastest speed (m/s).
        phi_max: the config's steering limit (rad).
    """

    def __init__(self, space: spaces.Space[Any], v_min: float, v_max: float, phi_max: float):
        self.v_min, self.v_max, self.phi_max = float(v_min), float(v_max), float(phi_max)
        self.primitives = primitive_controls(v_min, v_max, phi_max)
        if isinstance(space, spaces.Discrete):
            self.mode = "discrete"
            self._start = int(space.start)
        elif isinstance(space, spaces.Box) and space.shape in ((2,), (3,)):
            self.mode = "hybrid" if space.shape == (3,) else "control"
            self._dtype = space.dtype
        else:
            raise ValueError(
                f"action space {space} is not one of the env's: Box(-1, 1, (3,)) (hybrid), "
                "Box(-1, 1, (2,)) (control) or Discrete (discrete)"
            )

    def encode(self, controls: FloatArray) -> list[Any]:
        """One action per row of ``controls`` (``(n, 2)``: ``v, phi``)."""
        if self.mode == "discrete":
            return [self._start + int(k) for k in self.nearest_primitive(controls)]
        half = (self.v_max - self.v_min) / 2.0
        speed = (controls[:, 0] - (self.v_max + self.v_min) / 2.0) / half if half > 0 else 0.0
        steer = controls[:, 1] / self.phi_max if self.phi_max > 0 else 0.0
        width = 3 if self.mode == "hybrid" else 2
        actions = np.full((len(controls), width), -1.0)
        actions[:, 0] = speed
        actions[:, 1] = steer
        actions = np.clip(np.nan_to_num(actions), -1.0, 1.0).astype(self._dtype)
        return list(actions)

    def nearest_primitive(self, controls: FloatArray) -> NDArray[np.intp]:
        """Index of the primitive nearest to each control."""
        scale = np.array([max(self.v_max, 1e-9), max(self.phi_max, 1e-9)])
        gaps = (controls[:, None, :] - self.primitives[None]) / scale
        nearest: NDArray[np.intp] = np.argmin((gaps**2).sum(-1), axis=1)
        return nearest


def poses_from_observations(own_poses: FloatArray, width: float, height: float) -> FloatArray:
    """``(n, 3)`` poses ``x, y, theta`` from ``(n, 6)`` ``own_pose`` parts.

    Any input gives finite poses inside the area: NaN becomes 0 and positions are clipped, so
    that a scripted policy never fails on a strange observation.
    """
    pose = np.nan_to_num(np.asarray(own_poses, dtype=np.float64), posinf=1.0, neginf=-1.0)
    x = np.clip(pose[:, 0], 0.0, 1.0) * width
    y = np.clip(pose[:, 1], 0.0, 1.0) * height
    theta = np.arctan2(pose[:, 3], pose[:, 2])
    return np.stack([x, y, theta], axis=1)
