"""A pinhole (perspective) camera: pixel <-> view direction, in the ENU frame of the viewer.

The optical axis points at azimuth ``yaw_deg`` (clockwise from north) and elevation ``pitch_deg``;
``roll_deg`` turns the camera about that axis, clockwise as seen from behind it (the image's right
edge dips). ``fov_deg`` is the horizontal field of view; pixels are square. Pixel ``(row, col)`` has
its centre at image coordinates ``(row + 0.5, col + 0.5)``, row 0 at the top. The angles are array
fields, so a fit can refine the camera's pointing.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp

from ._geometry import direction


def _float(x):
    return jnp.asarray(x, dtype=jnp.result_type(float))


class PinholeCamera(eqx.Module):
    """A perspective camera ``height x width`` with field of view and pointing (see module doc)."""

    fov_deg: jax.Array = eqx.field(converter=_float)
    yaw_deg: jax.Array = eqx.field(converter=_float)
    pitch_deg: jax.Array = eqx.field(converter=_float)
    roll_deg: jax.Array = eqx.field(converter=_float)
    width: int = eqx.field(static=True)
    height: int = eqx.field(static=True)

    def __check_init__(self):
        if not (isinstance(self.width, int) and isinstance(self.height, int) and self.width > 0 and self.height > 0):
            raise ValueError(f"width and height must be positive integers, got {self.width} x {self.height}")
        if not isinstance(self.fov_deg, jax.core.Tracer) and not (0.0 < float(self.fov_deg) < 180.0):
            raise ValueError(f"fov_deg must be in (0, 180) degrees, got {float(self.fov_deg)}")

    def basis(self):
        """Unit vectors (right, up, forward) ``[3]`` each, in ENU."""
        yaw, pitch, roll = (jnp.deg2rad(a) for a in (self.yaw_deg, self.pitch_deg, self.roll_deg))
        forward = direction(yaw, pitch)
        right0 = jnp.stack([jnp.cos(yaw), -jnp.sin(yaw), jnp.zeros_like(yaw)])
        up0 = jnp.cross(right0, forward)
        right = jnp.cos(roll) * right0 - jnp.sin(roll) * up0
        up = jnp.sin(roll) * right0 + jnp.cos(roll) * up0
        return right, up, forward

    def _scale(self):
        return jnp.tan(jnp.deg2rad(self.fov_deg) / 2.0) / (self.width / 2.0)  # tangent per pixel

    def directions(self):
        """View direction of every pixel ``[height, width, 3]`` and a mask (all True)."""
        right, up, forward = self.basis()
        s = self._scale()
        x = (jnp.arange(self.width) + 0.5 - self.width / 2.0) * s
        y = (self.height / 2.0 - jnp.arange(self.height) - 0.5) * s
        d = forward + x[None, :, None] * right + y[:, None, None] * up
        return d / jnp.linalg.norm(d, axis=-1, keepdims=True), jnp.ones((self.height, self.width), dtype=bool)

    def pixel_from_direction(self, directions):
        """Image coordinates ``(row, col)`` ``[...]`` of directions ``[..., 3]`` (pixel centres at
        ``+0.5``), and whether each lies in front of the camera and inside the image."""
        right, up, forward = self.basis()
        d = jnp.asarray(directions)
        z = d @ forward
        in_front = z > 0
        z_safe = jnp.where(in_front, z, 1.0)
        s = self._scale()
        col = (d @ right) / z_safe / s + self.width / 2.0
        row = self.height / 2.0 - (d @ up) / z_safe / s
        inside = in_front & (col >= 0) & (col <= self.width) & (row >= 0) & (row <= self.height)
        return row, col, inside
