"""The scene model every method renders: camera, lights, media, opaque meshes, background.

A Scene is a plain value: the Blender side builds one (``operators/scene_from_blender.py``),
the built-in scenes build one (``core/model/builtin_scenes.py``), and it can be turned back into a
Blender scene (``operators/scene_to_blender.py``) so Cycles renders the same thing.
"""

from __future__ import annotations

import hashlib
import weakref
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import SceneError
from .camera import Camera
from .geometry import Mesh, intersect_aabb, intersect_triangles, scene_triangles
from .lights import Light
from .media import Medium


@dataclass(frozen=True)
class Scene:
    """camera; lights (sun, point, spot); media; opaque meshes;
    background: constant RGB radiance of the world (W/(m^2 sr)), seen behind the medium
    and lighting it from every direction."""

    camera: Camera | None
    lights: tuple[Light, ...] = ()
    media: tuple[Medium, ...] = ()
    meshes: tuple[Mesh, ...] = ()
    background: np.ndarray = field(default_factory=lambda: np.zeros(3))
    name: str = "scene"
    description: str = ""
    #: an environment seen behind the medium instead of ``background`` (a world image:
    #: core/model/world_light.py EnvironmentMap, radiance(d) for unit directions d (..., 3))
    environment: object = field(default=None, metadata={"fingerprint_omit_default": True})

    def __post_init__(self):
        object.__setattr__(self, "lights", tuple(self.lights))
        object.__setattr__(self, "media", tuple(self.media))
        object.__setattr__(self, "meshes", tuple(self.meshes))
        bg = np.broadcast_to(np.asarray(self.background, float), (3,)).copy()
        if not np.all(np.isfinite(bg)) or np.any(bg < 0):
            raise SceneError(f"background radiance must be finite and >= 0, got {bg.tolist()}")
        object.__setattr__(self, "background", bg)

    # ------------------------------------------------------------------ checks

    def validate(self, need_lights: bool = False) -> Scene:
        """Raise SceneError naming what is missing; return self when renderable."""
        if self.camera is None:
            raise SceneError("the scene has no camera")
        if not self.media:
            raise SceneError("the scene has no volume (no medium to render)")
        if need_lights and not self.lights:
            raise SceneError("the scene has no lights")
        return self

    def with_resolution(self, width: int, height: int) -> Scene:
        return replace(self, camera=self.camera.with_resolution(width, height))

    # ------------------------------------------------------------------ queries

    def bounds(self):
        """World AABB (lo, hi) of all media (metres)."""
        los, his = zip(*(m.bounds() for m in self.media))
        return np.min(los, axis=0), np.max(his, axis=0)

    def medium_interval(self, o: np.ndarray, d: np.ndarray, t_far=None):
        """Entry and exit distances (metres) of rays (..., 3) through the union of the
        media boxes, clipped to [clip_start, min(t_far, clip_end)]. Misses have t1 <= t0."""
        lo, hi = self.bounds()
        t0, t1 = intersect_aabb(o, d, lo, hi)
        cam = self.camera
        t0 = np.maximum(t0, cam.clip_start if cam else 0.0)
        t1 = np.minimum(t1, cam.clip_end if cam else np.inf)
        if t_far is not None:
            t1 = np.minimum(t1, t_far)
        return t0, t1

    def opaque_hit(self, o: np.ndarray, d: np.ndarray):
        """Nearest opaque hit: (t (...) with inf on a miss, mesh index (...) or -1)."""
        shape = o.shape[:-1]
        tris, owner = scene_triangles(self.meshes)
        if len(tris) == 0:
            return np.full(shape, np.inf), np.full(shape, -1)
        t, k = intersect_triangles(o.reshape(-1, 3), d.reshape(-1, 3), tris)
        mesh = np.where(k >= 0, owner[np.maximum(k, 0)], -1)
        return t.reshape(shape), mesh.reshape(shape)

    def background_radiance(self, d: np.ndarray) -> np.ndarray:
        """The world radiance (..., 3) W/(m^2 sr) seen along unit directions d (..., 3):
        the environment's when there is one, else the constant background."""
        d = np.asarray(d, float)
        if self.environment is None:
            return np.broadcast_to(self.background, d.shape).copy()
        return self.environment.radiance(d)

    def extinction(self, x: np.ndarray) -> np.ndarray:
        """Total sigma_t (..., 3) in 1/m at world points x (..., 3)."""
        out = np.zeros(np.shape(x)[:-1] + (3,))
        for m in self.media:
            out += m.extinction(x)
        return out

    def min_feature_size(self) -> float:
        """A length (metres) a march must resolve: the smallest voxel, else 1/64 of the
        media's bounding box diagonal."""
        sizes = [m.density.feature_size for m in self.media if m.density.feature_size is not None]
        lo, hi = self.bounds()
        return min(sizes) if sizes else float(np.linalg.norm(hi - lo)) / 64.0

    def fingerprint(self, camera: bool = True) -> str:
        """A stable hash of everything that affects an image (for caches). With
        ``camera=False``, of what per-scene state depends on (media, lights, meshes): the
        key of the state a moving view, another background or another film reuses."""
        h = hashlib.sha256()

        def feed(v):
            if isinstance(v, np.ndarray):
                h.update(f"{v.shape}{v.dtype}".encode())
                h.update(array_digest(v))
            elif hasattr(v, "__dataclass_fields__"):
                h.update(type(v).__name__.encode())
                for k, f in v.__dataclass_fields__.items():
                    value = getattr(v, k)
                    if f.metadata.get("fingerprint_omit_default") and not isinstance(value, np.ndarray) \
                            and value == f.default:
                        continue  # a field added later: old keys stay valid while it is unset
                    feed(value)
            elif isinstance(v, (list, tuple)):
                for x in v:
                    feed(x)
            else:
                h.update(repr(v).encode())

        if camera:
            feed(self)
        else:
            for part in (self.lights, self.media, self.meshes):
                feed(part)
        return h.hexdigest()[:16]


#: digests of large arrays by id, dropped with the array: hashing a 256^3 grid takes tens
#: of milliseconds, too much for every viewport frame. Arrays in a Scene are values, never
#: written after construction.
_DIGESTS: dict[int, tuple] = {}


def array_digest(a: np.ndarray) -> bytes:
    """sha256 of the array's bytes (memoised for arrays of more than 64 KiB)."""
    if a.nbytes < 65536:
        return hashlib.sha256(np.ascontiguousarray(a).tobytes()).digest()
    hit = _DIGESTS.get(id(a))
    if hit is not None and hit[0]() is a:
        return hit[1]
    digest = hashlib.sha256(np.ascontiguousarray(a).tobytes()).digest()
    _DIGESTS[id(a)] = (weakref.ref(a, lambda _, k=id(a): _DIGESTS.pop(k, None)), digest)  # noqa: B008 (the key, bound now)
    return digest
