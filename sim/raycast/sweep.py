"""Bounding spheres of moving meshes swept over a cast's time span, for every cruising mesh at once.

A mesh whose bounding sphere (body centre b, radius r) rides a motion with speed at most v and yaw rate
at most w stays, over [t_mid - h, t_mid + h], within r + (v + w |b|) h of where its centre is at t_mid
(SceneCaster._sweep, one motion at a time). A cruising rigid motion (sim.motion.RigidMotion without
acceleration: constant body velocity u + i v, vertical speed v_z and yaw rate w from heading psi0 at
position p0) has that centre in closed form,

    c(t) = p0 + e^{i psi0} (u + i v) I0(t) + R(psi0 + w t) b,   I0(t) = t e^{i w t / 2} sinc(w t / 2 pi),

(RigidMotion.center_m's I0; z: z0 + v_z t + b_z) and a constant speed, so the spheres of all such meshes
are a few array operations instead of two motion calls per mesh. The values agree with the per-motion
ones to float64 rounding (~1e-12 m at km), far inside the swept test's pad (kernels.SWEPT_PAD_M): the
sphere is a conservative cull, so the hits are the same.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sim.motion import BodyMotion, PosesAt, RigidMotion

Array = np.ndarray


def is_cruising(motion: BodyMotion) -> bool:
    """A rigid planar motion without acceleration (exactly the type: subclasses may move otherwise)."""
    return type(motion) is RigidMotion and motion.accel_mps2 == 0.0


class CruisingMotions:
    """K cruising motions (`is_cruising`) evaluated together: the swept bounding spheres (body centres
    (K, 3) and radii (K,) of the meshes' spheres) and the poses and velocities at per-element times."""

    def __init__(
        self, motions: Sequence[RigidMotion], body_centres: Array | None = None, radii: Array | None = None
    ):
        self.p0 = np.array([m.position_m for m in motions], dtype=np.float64).reshape(-1, 3)
        self.yaw = np.array([m.yaw_rad for m in motions], dtype=np.float64)
        self.yaw_rate = np.array([m.yaw_rate_radps for m in motions], dtype=np.float64)
        v = np.array([m.velocity_body_mps for m in motions], dtype=np.float64).reshape(-1, 3)
        self.v_body = v
        self.v_xy = (v[:, 0] + 1j * v[:, 1]) * np.exp(1j * self.yaw)  # world horizontal velocity at t = 0
        self.v_z = v[:, 2]
        k = len(motions)
        self.body_centre = np.zeros((k, 3)) if body_centres is None else np.asarray(body_centres, np.float64)
        # radius plus the growth rate: speed (constant) plus the yaw rate's swing of the sphere's centre
        self.radius = np.zeros(k) if radii is None else np.asarray(radii, dtype=np.float64)
        self.growth = np.linalg.norm(v, axis=1) + np.abs(self.yaw_rate) * np.linalg.norm(
            self.body_centre, axis=1
        )
        self._last_spans: tuple[Array, Array, tuple[Array, Array]] | None = None

    def swept(self, t_lo: float, t_hi: float) -> tuple[Array, Array]:
        """Centres (K, 3) at mid-time and radii (K,) of the spheres swept over [t_lo, t_hi]."""
        centres, radii = self._swept_spans(np.array([t_lo]), np.array([t_hi]))
        return centres[0], radii[0]

    def swept_spans(self, t_lo: Array, t_hi: Array) -> tuple[Array, Array]:
        """Centres (S, K, 3) at mid-time and radii (S, K) (read-only) of the spheres swept over the S spans
        [t_lo[s], t_hi[s]]; the last spans' are kept: a cast asks for its slices' once for the own body's
        meshes and once for the actors'."""
        last = self._last_spans
        if last is not None and np.array_equal(last[0], t_lo) and np.array_equal(last[1], t_hi):
            return last[2]
        spheres = self._swept_spans(t_lo, t_hi)
        for a in spheres:
            a.setflags(write=False)
        self._last_spans = (t_lo.copy(), t_hi.copy(), spheres)
        return spheres

    def _swept_spans(self, t_lo: Array, t_hi: Array) -> tuple[Array, Array]:
        t, half = (0.5 * (t_lo + t_hi))[:, None], (0.5 * (t_hi - t_lo))[:, None]
        x = 0.5 * self.yaw_rate * t
        i0 = t * np.exp(1j * x) * np.sinc(x / np.pi)
        xy = self.v_xy * i0
        psi = self.yaw + self.yaw_rate * t
        c, s = np.cos(psi), np.sin(psi)
        b = self.body_centre
        centres = np.stack(
            [
                self.p0[:, 0] + xy.real + (c * b[:, 0] - s * b[:, 1]),
                self.p0[:, 1] + xy.imag + (s * b[:, 0] + c * b[:, 1]),
                self.p0[:, 2] + self.v_z * t + b[:, 2],
            ],
            axis=-1,
        )
        return centres, self.radius + self.growth * half

    def poses_at(self, mesh: Array, times: Array) -> PosesAt:
        """The poses (M,) of meshes mesh (M,) (rows of this set) at times (M,): RigidMotion.poses_at's
        operations in its order, element by element, so the same bits as one call per mesh."""
        yaw, rate, v = self.yaw[mesh], self.yaw_rate[mesh], self.v_body[mesh]
        psi = yaw + rate * times
        half = 0.5 * rate * times
        i0 = np.where(rate == 0.0, times.astype(complex), times * np.exp(1j * half) * np.sinc(half / np.pi))
        xy = np.exp(1j * yaw) * ((v[:, 0] + 1j * v[:, 1]) * i0)
        p0 = self.p0[mesh]
        centre = np.column_stack([p0[:, 0] + xy.real, p0[:, 1] + xy.imag, p0[:, 2] + v[:, 2] * times])
        return PosesAt(np.cos(psi), np.sin(psi), centre)

    def velocity_mps(self, mesh: Array, times: Array) -> Array:
        """World velocities (M, 3) of the origins of meshes mesh (M,) at times (M,): the operations of
        RigidMotion.velocity_mps in its order (acceleration 0), so the same bits."""
        yaw, rate, v = self.yaw[mesh], self.yaw_rate[mesh], self.v_body[mesh]
        w = np.exp(1j * (yaw + rate * times)) * (v[:, 0] + 0.0 * times + 1j * v[:, 1])
        return np.column_stack([w.real, w.imag, v[:, 2]])
