"""Perspective camera and primary rays.

Convention (Blender's): the camera looks along its local -Z axis with +Y up. Images are
arrays of shape (height, width, channels) with row 0 at the top. A pixel (column i, row r)
covers the continuous pixel coordinates [i, i+1] x [r, r+1], its centre at (i+0.5, r+0.5).

The GPU path uses the same 3x3 ``pixel_to_direction`` matrix as the numpy path, so both
shoot exactly the same rays.

A camera can be a crop of a larger image (``Camera.crop``): its width x height pixels are
the full image's pixels (x0 + i, y0 + r), with the full image's pixel-to-direction matrix
and the full image's pixel indices (which the per-pixel noise offsets hash), so a tile
shoots bit for bit the rays of those pixels in the one-shot render.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import SceneError


def _as_matrix(m) -> np.ndarray:
    a = np.asarray(m, dtype=np.float64)
    if a.shape != (4, 4) or not np.all(np.isfinite(a)):
        raise SceneError("a camera transform must be a finite 4x4 matrix")
    return a


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    to_world: 4x4 camera-to-world matrix (metres), Blender convention.
    fov_x: full horizontal field of view (radians).
    width, height: image size in pixels.
    clip_start, clip_end: near and far clipping distances along the ray (metres).
    tile: None, or (x0, y0, full_width, full_height) when this camera is the crop of a larger
        image whose pixel (x0, y0) (row from the top) is this image's pixel (0, 0) (``crop``).
    """

    to_world: np.ndarray = field(repr=False)
    fov_x: float
    width: int
    height: int
    clip_start: float = 0.0
    clip_end: float = 1.0e6
    # omitted from Scene.fingerprint when None, so uncropped scenes keep their cache keys
    tile: tuple | None = field(default=None, metadata={"fingerprint_omit_default": True})

    def __post_init__(self):
        object.__setattr__(self, "to_world", _as_matrix(self.to_world))
        if not (0.0 < self.fov_x < np.pi):
            raise SceneError(f"camera field of view {self.fov_x} rad is outside (0, pi)")
        if int(self.width) < 1 or int(self.height) < 1:
            raise SceneError(f"image size {self.width}x{self.height} must be at least 1x1")
        object.__setattr__(self, "width", int(self.width))
        object.__setattr__(self, "height", int(self.height))
        if self.tile is not None:
            x0, y0, fw, fh = (int(v) for v in self.tile)
            if not (0 <= x0 and x0 + self.width <= fw and 0 <= y0 and y0 + self.height <= fh):
                raise SceneError(f"a {self.width}x{self.height} crop at ({x0}, {y0}) does not fit in "
                                 f"the {fw}x{fh} image")
            object.__setattr__(self, "tile", (x0, y0, fw, fh))

    @classmethod
    def look_at(cls, eye, target, fov_x, width, height, up=(0.0, 0.0, 1.0), **kw) -> Camera:
        """A camera at ``eye`` (metres) looking at ``target`` with world ``up``."""
        eye = np.asarray(eye, float)
        forward = np.asarray(target, float) - eye
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(up, float))
        if np.linalg.norm(right) < 1e-9:  # looking straight along `up`
            right = np.cross(forward, (0.0, 1.0, 0.0))
        right /= np.linalg.norm(right)
        cam_up = np.cross(right, forward)
        m = np.eye(4)
        m[:3, 0], m[:3, 1], m[:3, 2], m[:3, 3] = right, cam_up, -forward, eye
        return cls(m, float(fov_x), width, height, **kw)

    @classmethod
    def from_view_projection(cls, view, projection, width: int, height: int) -> Camera:
        """The camera of a 4x4 world-to-view matrix and an OpenGL perspective projection
        (Blender's RegionView3D.view_matrix and window_matrix), for a width x height image.

        fov_x = 2 atan(1 / P[0, 0]); the near and far planes become clip_start/clip_end
        (measured along the ray here, along the view axis in OpenGL: a ray at the image
        corner clips slightly nearer). Off-centre (shifted) and orthographic projections
        are refused: the core camera has neither."""
        v = _as_matrix(view)
        p = _as_matrix(projection)
        if abs(p[3, 3]) > 1e-9 or abs(p[3, 2] + 1.0) > 1e-6:
            raise SceneError("only perspective views are supported (this view is orthographic)")
        if abs(p[0, 2]) > 1e-6 or abs(p[1, 2]) > 1e-6:
            raise SceneError("off-centre (shifted) projections are not supported")
        if p[0, 0] <= 0 or p[1, 1] <= 0:
            raise SceneError("the projection matrix has a non-positive focal term")
        fov_x = 2.0 * np.arctan(1.0 / p[0, 0])
        a, b = p[2, 2], p[2, 3]
        near, far = b / (a - 1.0), b / (a + 1.0)
        if not (0.0 <= near < far):
            near, far = 0.0, 1.0e6
        return cls(np.linalg.inv(v), float(fov_x), width, height, clip_start=float(near), clip_end=float(far))

    def view_matrix(self) -> np.ndarray:
        """4x4 world-to-view matrix (the inverse of to_world with unit axes)."""
        m = self.to_world.copy()
        for k in range(3):
            m[:3, k] /= np.linalg.norm(m[:3, k])
        return np.linalg.inv(m)

    def projection_matrix(self, near: float = 0.01, far: float = 1000.0) -> np.ndarray:
        """OpenGL perspective projection of this camera (square pixels)."""
        tx, ty = self.tan_half_fov
        p = np.zeros((4, 4))
        p[0, 0], p[1, 1] = 1.0 / tx, 1.0 / ty
        p[2, 2], p[2, 3] = (far + near) / (near - far), 2.0 * far * near / (near - far)
        p[3, 2] = -1.0
        return p

    def with_resolution(self, width: int, height: int) -> Camera:
        """The same view as a whole (uncropped) image of width x height pixels."""
        return replace(self, width=int(width), height=int(height), tile=None)

    def crop(self, x0: int, y0: int, width: int, height: int) -> Camera:
        """The width x height pixels of this image starting at column x0, row y0 (from the
        top): the same rays, pixel for pixel (the pixel-to-direction mapping is shifted,
        not rescaled). A crop of a crop is a crop of the full image."""
        ox, oy = self.tile_origin
        fw, fh = self.full_size
        if not (0 <= x0 and x0 + width <= self.width and 0 <= y0 and y0 + height <= self.height):
            raise SceneError(f"a {width}x{height} crop at ({x0}, {y0}) does not fit in the "
                             f"{self.width}x{self.height} image")
        return replace(self, width=int(width), height=int(height), tile=(ox + int(x0), oy + int(y0), fw, fh))

    @property
    def tile_origin(self) -> tuple[int, int]:
        """(column, row from the top) of this image's pixel (0, 0) in the full image."""
        return (self.tile[0], self.tile[1]) if self.tile else (0, 0)

    @property
    def full_size(self) -> tuple[int, int]:
        """(width, height) of the full image this camera belongs to (its own when uncropped)."""
        return (self.tile[2], self.tile[3]) if self.tile else (self.width, self.height)

    @property
    def position(self) -> np.ndarray:
        return self.to_world[:3, 3].copy()

    @property
    def tan_half_fov(self) -> tuple[float, float]:
        """(tan(fov_x/2), tan(fov_y/2)) of the full image; square pixels."""
        tx = float(np.tan(0.5 * self.fov_x))
        fw, fh = self.full_size
        return tx, tx * fh / fw

    def pixel_to_direction(self) -> np.ndarray:
        """3x3 matrix M: the (unnormalised) world direction through continuous pixel
        coordinate (px, py) of the full image, py measured from the top, is M @ (px, py, 1)."""
        tx, ty = self.tan_half_fov
        fw, fh = self.full_size
        rot = self.to_world[:3, :3]
        # Normalise the axes so that a scaled camera object does not distort the frustum.
        right = rot[:, 0] / np.linalg.norm(rot[:, 0])
        up = rot[:, 1] / np.linalg.norm(rot[:, 1])
        fwd = -rot[:, 2] / np.linalg.norm(rot[:, 2])
        m = np.empty((3, 3))
        m[:, 0] = right * (2.0 * tx / fw)
        m[:, 1] = up * (-2.0 * ty / fh)
        m[:, 2] = fwd - right * tx + up * ty
        return m

    def rays(self, offset=(0.5, 0.5)) -> tuple[np.ndarray, np.ndarray]:
        """Primary rays: origins and unit directions, each (height, width, 3).

        offset: position inside each pixel, (0.5, 0.5) is the centre; an array of shape
        (height, width, 2) gives one offset per pixel (for antialiasing or jitter). A crop's
        pixels are at their full-image coordinates.
        """
        off = np.asarray(offset, float)
        x0, y0 = self.tile_origin
        px = np.arange(x0, x0 + self.width)[None, :] + (off[..., 0] if off.ndim == 3 else off[0])
        py = np.arange(y0, y0 + self.height)[:, None] + (off[..., 1] if off.ndim == 3 else off[1])
        px, py = np.broadcast_arrays(px, py)
        m = self.pixel_to_direction()
        d = px[..., None] * m[:, 0] + py[..., None] * m[:, 1] + m[:, 2]
        d /= np.linalg.norm(d, axis=-1, keepdims=True)
        o = np.broadcast_to(self.position, d.shape).copy()
        return o, d

    def project(self, points) -> np.ndarray:
        """World points (..., 3) to continuous pixel coordinates (..., 2) of this image (row
        from top; a crop's own coordinates); points behind the camera give NaN."""
        p = np.asarray(points, float) - self.position
        m = self.pixel_to_direction()
        q = p @ np.linalg.inv(m).T
        with np.errstate(divide="ignore", invalid="ignore"):
            xy = q[..., :2] / q[..., 2:3]
        xy[q[..., 2] <= 0] = np.nan
        return xy - np.asarray(self.tile_origin, float)
