"""Static and moving obstacles, and batched distance queries against them.

An obstacle is a sphere or a vertical cylinder (axis along z, capped at ``±height/2`` about
its centre). Its centre moves in closed form, so that it can be evaluated at any time
without integrating:

    c(t) = c0 + v0 t + a ⊙ (sin(ω t + ψ) − sin ψ)
    ċ(t) = v0 + a ω ⊙ cos(ω t + ψ)

(⊙ per axis). ``v0`` alone is a constant drift; ``a``, ``ω``, ``ψ`` give oscillating or
circling motion. The paper's second dynamic obstacle, ``ċ = (cos t, sin t, 0)``, is
``a = (1, 1, 0)``, ``ω = 1``, ``ψ = (0, −π/2, 0)`` (``Obstacle.circling`` builds it).

``ObstacleField`` holds the obstacles of B scenes as padded arrays (B, K) with a mask, and
answers signed distance and outward normal for many points against all obstacles at once.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import numpy as np

from ..compiled import geometry as geometry_kernels
from ..compiled.arrays import constant
from ..compiled.dispatch import accelerated
from ..validation import MAX_SPEED, coerce_fields, require_at_most, require_positive

Array = np.ndarray

__all__ = ["Obstacle", "ObstacleField", "SPHERE", "CYLINDER", "FAR_DISTANCE"]

SPHERE = 0
CYLINDER = 1
_KINDS = {"sphere": SPHERE, "cylinder": CYLINDER}

#: Distance [m] reported against padding slots (no obstacle): finite, so that minima and
#: observations never carry inf, and far beyond any scene.
FAR_DISTANCE = 1.0e6


def _vec3(name: str, value: Sequence[float]) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ValueError(f"Obstacle.{name} must be 3 finite numbers, got {value!r}")
    return tuple(float(x) for x in arr)  # type: ignore[return-value]


#: the fastest an obstacle may move [m/s]: faster than any vessel (a torpedo makes some 30 m/s),
#: so that what the vehicles observe of it (relative positions within the sensor range, its
#: velocity) stays far inside the observations' bound
MAX_OBSTACLE_SPEED = MAX_SPEED
#: the fastest an obstacle may oscillate [rad/s]: beyond the control rate's Nyquist frequency
#: (π / 0.01 s ≈ 314 rad/s at the default 10 ms) its motion is aliasing, not a path
MAX_ANGULAR_FREQUENCY = 100.0


@dataclass(frozen=True)
class Obstacle:
    """One obstacle.

    Attributes:
        kind: ``"sphere"`` or ``"cylinder"`` (vertical axis).
        center: centre at t = 0 [m]; for a cylinder, the middle of its axis.
        radius: [m].
        height: full height of a cylinder [m] (ignored for spheres); the default reaches far
            beyond any scene, i.e. a pillar from the floor to the surface.
        velocity: constant drift v0 [m/s].
        amplitude: per-axis oscillation amplitude a [m].
        angular_frequency: ω [rad/s].
        phase: per-axis phase ψ [rad].
    """

    kind: str = "sphere"
    center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius: float = 1.0
    height: float = 1.0e4
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)
    amplitude: tuple[float, float, float] = (0.0, 0.0, 0.0)
    angular_frequency: float = 0.0
    phase: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        coerce_fields(self)
        if self.kind not in _KINDS:
            raise ValueError(f"unknown obstacle kind {self.kind!r}; expected one of {sorted(_KINDS)}")
        for name in ("center", "velocity", "amplitude", "phase"):
            object.__setattr__(self, name, _vec3(name, getattr(self, name)))
        require_positive(self, ("radius", "height"))
        require_at_most(self, "radius", 1.0e4, "m", "an obstacle the size of a sea")
        require_at_most(self, "height", 1.0e4, "m", "an obstacle taller than the ocean is deep")
        require_at_most(self, "center", 1.0e5, "m", "an obstacle 100 km from the scene")
        require_at_most(self, "amplitude", 1.0e4, "m", "an oscillation wider than the obstacle may be large")
        require_at_most(self, "angular_frequency", MAX_ANGULAR_FREQUENCY, "rad/s", "faster than the control rate sees")
        speed = float(np.linalg.norm(self.velocity) + np.linalg.norm(self.amplitude) * abs(self.angular_frequency))
        if speed > MAX_OBSTACLE_SPEED:
            raise ValueError(
                f"Obstacle moves at up to {speed:.3g} m/s (|velocity| + |amplitude|·ω); at most {MAX_OBSTACLE_SPEED:g} "
                "m/s, faster than any vessel, is accepted"
            )

    @classmethod
    def circling(
        cls, center: Sequence[float], radius: float, speed: float = 1.0, angular_frequency: float = 1.0, **kwargs
    ) -> "Obstacle":
        """An obstacle whose velocity is ``speed · (cos ωt, sin ωt, 0)`` (paper §5.5, obstacle 2)."""
        amp = speed / angular_frequency
        return cls(
            center=tuple(center),
            radius=radius,
            amplitude=(amp, amp, 0.0),
            angular_frequency=angular_frequency,
            phase=(0.0, -np.pi / 2, 0.0),
            **kwargs,
        )

    @property
    def is_moving(self) -> bool:
        return any(self.velocity) or (self.angular_frequency != 0.0 and any(self.amplitude))


@dataclass(eq=False)
class ObstacleField:
    """The obstacles of B scenes as padded arrays; slot k of scene b is used where ``active[b, k]``.

    Attributes (all arrays (B, K, ...)):
        kind: SPHERE or CYLINDER.
        center0, velocity, amplitude, phase: (B, K, 3).
        radius, half_height, angular_frequency: (B, K).
        active: (B, K) bool.
    """

    kind: Array
    center0: Array
    radius: Array
    half_height: Array
    velocity: Array
    amplitude: Array
    angular_frequency: Array
    phase: Array
    active: Array
    _static: bool = field(init=False, default=True)

    def __post_init__(self) -> None:
        coerce_fields(self)
        moving = np.any(self.velocity != 0.0, axis=-1) | (
            (self.angular_frequency != 0.0) & np.any(self.amplitude != 0.0, axis=-1)
        )
        self._static = not bool(np.any(moving & self.active))
        #: (B, K) bool, where the slot holds a cylinder
        self.is_cylinder = self.kind == CYLINDER

    @classmethod
    def build(cls, obstacles: Sequence[Obstacle] | Sequence[Sequence[Obstacle]], num_scenes: int) -> "ObstacleField":
        """Pad per-scene obstacle lists into arrays.

        Args:
            obstacles: one list shared by every scene, or a list of B lists.
            num_scenes: B.
        """
        obstacles = list(obstacles)
        if obstacles and not isinstance(obstacles[0], Obstacle):
            per_scene = [list(o) for o in obstacles]
            if len(per_scene) != num_scenes:
                raise ValueError(f"got obstacle lists for {len(per_scene)} scenes, expected {num_scenes}")
        else:
            per_scene = [obstacles] * num_scenes
        for scene in per_scene:
            for obs in scene:
                if not isinstance(obs, Obstacle):
                    raise ValueError(f"expected Obstacle instances, got {type(obs).__name__}")
        K = max((len(s) for s in per_scene), default=0)
        B = num_scenes
        f = cls(
            kind=np.zeros((B, K), dtype=np.int8),
            center0=np.zeros((B, K, 3)),
            radius=np.ones((B, K)),
            half_height=np.ones((B, K)),
            velocity=np.zeros((B, K, 3)),
            amplitude=np.zeros((B, K, 3)),
            angular_frequency=np.zeros((B, K)),
            phase=np.zeros((B, K, 3)),
            active=np.zeros((B, K), dtype=bool),
        )
        for b, scene in enumerate(per_scene):
            for k, obs in enumerate(scene):
                f.kind[b, k] = _KINDS[obs.kind]
                f.center0[b, k] = obs.center
                f.radius[b, k] = obs.radius
                f.half_height[b, k] = 0.5 * obs.height
                f.velocity[b, k] = obs.velocity
                f.amplitude[b, k] = obs.amplitude
                f.angular_frequency[b, k] = obs.angular_frequency
                f.phase[b, k] = obs.phase
                f.active[b, k] = True
        f.__post_init__()
        return f

    @property
    def num_scenes(self) -> int:
        return self.active.shape[0]

    @property
    def num_slots(self) -> int:
        """K, the padded number of obstacles per scene."""
        return self.active.shape[1]

    @property
    def is_static(self) -> bool:
        """True when no active obstacle moves."""
        return self._static

    def speed_bound(self) -> Array:
        """Largest speed any obstacle of each scene can have, (B,) [m/s]."""
        if self.num_slots == 0:
            return np.zeros(self.num_scenes)
        peak = np.linalg.norm(self.velocity, axis=-1) + np.linalg.norm(self.amplitude, axis=-1) * np.abs(
            self.angular_frequency
        )
        return np.where(self.active, peak, 0.0).max(axis=-1)

    def centers(self, t: Array) -> Array:
        """Obstacle centres at per-scene times t (B,), shape (B, K, 3) [m]."""
        if self._static:
            return self.center0
        t = np.asarray(t, dtype=float)[:, None, None]
        w = self.angular_frequency[..., None]
        osc = self.amplitude * (np.sin(w * t + self.phase) - np.sin(self.phase))
        return self.center0 + self.velocity * t + osc

    def velocities(self, t: Array) -> Array:
        """Obstacle velocities at per-scene times t (B,), shape (B, K, 3) [m/s]."""
        if self._static:
            return constant(self.center0.shape)  # read-only, kept: this runs several times a period
        t = np.asarray(t, dtype=float)[:, None, None]
        w = self.angular_frequency[..., None]
        return self.velocity + self.amplitude * w * np.cos(w * t + self.phase)

    def _clearance_kernel(self, points: Array, t: Array, inflate: float = 0.0) -> Array:
        return geometry_kernels.obstacle_clearance(self, points, t, FAR_DISTANCE, inflate)

    @accelerated(_clearance_kernel)
    def clearance(self, points: Array, t: Array, inflate: float = 0.0) -> Array:
        """The least signed distance (B, P) [m] from each point (B, P, 3) to any obstacle's
        surface at the scenes' times ``t`` (B,) [s], less ``inflate`` [m] (a hull's radius); for a
        field with slots (``num_slots`` > 0)."""
        distance, _ = self.signed_distance(points, t, normals=False)
        return distance.min(axis=-1) - inflate

    def _distance_kernel(self, points: Array, t: Array, normals: bool = True) -> tuple[Array, None]:
        return geometry_kernels.obstacle_distance(self, np.asarray(points, dtype=float), t, FAR_DISTANCE), None

    @accelerated(_distance_kernel, eligible=lambda self, points, t, normals=True: not normals)
    def signed_distance(self, points: Array, t: Array, normals: bool = True) -> tuple[Array, Array | None]:
        """Signed distance from points to every obstacle's surface, and the outward normal.

        Args:
            points: (B, P, 3) [m].
            t: per-scene time (B,) [s].
            normals: also compute the normals (most of the cost); without, the same distances.

        Returns:
            distance (B, P, K) [m], negative inside; ``FAR_DISTANCE`` for padding slots.
            normal (B, P, K, 3), unit outward direction (the gradient of the distance), or None.
        """
        points = np.asarray(points, dtype=float)
        q = points[:, :, None, :] - self.centers(t)[:, None, :, :]
        radius = self.radius[:, None, :]
        # Sphere: ‖q‖ − r.
        sph_norm = np.sqrt(np.sum(q * q, axis=-1))
        sph_dist = sph_norm - radius
        # Vertical capped cylinder: radial and axial excess, combined as for a box in (ρ, z).
        rho = np.sqrt(q[..., 0] ** 2 + q[..., 1] ** 2)
        dr = rho - radius
        dz = np.abs(q[..., 2]) - self.half_height[:, None, :]
        out_r = np.maximum(dr, 0.0)
        out_z = np.maximum(dz, 0.0)
        out_norm = np.sqrt(out_r**2 + out_z**2)
        cyl_dist = np.minimum(np.maximum(dr, dz), 0.0) + out_norm
        is_cyl = (self.kind == CYLINDER)[:, None, :]
        active = self.active[:, None, :]
        distance = np.where(active, np.where(is_cyl, cyl_dist, sph_dist), FAR_DISTANCE)
        if not normals:
            return distance, None
        up = np.array([0.0, 0.0, 1.0])
        sph_normal = np.where((sph_norm > 1e-12)[..., None], q / np.maximum(sph_norm, 1e-12)[..., None], up)
        radial_dir = np.where(
            (rho > 1e-12)[..., None],
            np.stack((q[..., 0], q[..., 1], np.zeros_like(rho)), axis=-1) / np.maximum(rho, 1e-12)[..., None],
            np.array([1.0, 0.0, 0.0]),
        )
        axial_dir = np.where((q[..., 2] >= 0)[..., None], up, -up)
        corner = (dr > 0) & (dz > 0)
        corner_normal = (out_r[..., None] * radial_dir + out_z[..., None] * axial_dir) / np.maximum(out_norm, 1e-12)[
            ..., None
        ]
        face_normal = np.where((dr >= dz)[..., None], radial_dir, axial_dir)
        cyl_normal = np.where(corner[..., None], corner_normal, face_normal)
        normal = np.where(active[..., None], np.where(is_cyl[..., None], cyl_normal, sph_normal), 0.0)
        return distance, normal
