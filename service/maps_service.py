"""Profiles as the routes use them: parsed once per version, maps built once per parameters.

Maps are cached in memory (LRU, bounded in bytes) as the arrays and their
serialised ``.npz`` body, under a key of the profile's content hash and the
map parameters; the ETag is made of the same things, so every server process
on one database gives the same maps the same ETag. A measurement plane's metric
maps (:meth:`MapsService.plane_maps`) share the cache, keyed by the plane's
content hash too.
"""

from __future__ import annotations

import hashlib
import io
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Literal

import numpy as np

from calib.cache import BoundedLRU
from calib.camera import Intrinsics
from calib.errors import InputTooLargeError
from calib.maps import Direction, RemapTables, build_maps, optimal_new_camera
from calib.planes import Plane, metric_maps, metric_size
from calib.profiles import Profile
from calib.profiles.plausible import stored_profile
from service import maps_format
from service.budget import ByteBudget
from service.errors import TooLargeError, UnprocessableError
from service.records import ProfileVersion, StoredPlane
from service.store import Store

#: The map layouts the service serves.
ServedMapType = Literal["float32", "fixed16"]
#: The representations of ``GET maps``: numpy's ``.npz`` or the binary maps format.
MapsFormat = Literal["npz", "bin"]


@dataclass(frozen=True)
class MapsRequest:
    """The parameters of a map, normalised (so equal requests have equal keys)."""

    width: int
    height: int
    alpha: float | None
    direction: Direction
    map_type: ServedMapType

    def token(self) -> str:
        alpha = "none" if self.alpha is None else repr(float(self.alpha))
        return f"{self.width}x{self.height};a={alpha};{self.direction};{self.map_type}"


@dataclass(frozen=True)
class CachedMaps:
    etag: str
    version: int
    tables: RemapTables
    npz: bytes
    request: MapsRequest
    #: The ETag of the binary representation (each representation has its own).
    bin_etag: str

    @cached_property
    def bin_header(self) -> bytes:
        """The header of the binary body (computed on first use: its CRC reads the tables)."""
        t, r = self.tables, self.request
        assert t.map2 is not None  # the served map types have two tables
        return maps_format.header(
            t.map1, t.map2, t.camera_matrix, t.roi, r.map_type, r.direction, r.alpha,
            self.version, self.bin_etag,
        )  # fmt: skip

    @property
    def nbytes(self) -> int:
        arrays = [self.tables.map1, self.tables.map2]
        return len(self.npz) + sum(a.nbytes for a in arrays if a is not None)


def npz_bytes(tables: RemapTables, **extra: Any) -> bytes:
    """The body of ``GET maps``: ``map1``, ``map2``, ``camera_matrix``, ``roi`` (uncompressed),
    and the ``extra`` arrays."""
    buf = io.BytesIO()
    map2 = tables.map2 if tables.map2 is not None else np.zeros((0,), np.float32)
    np.savez(
        buf,
        map1=tables.map1,
        map2=map2,
        camera_matrix=np.asarray(tables.camera_matrix, dtype=np.float64),
        roi=np.asarray(tables.roi, dtype=np.int64),
        **extra,
    )
    return buf.getvalue()


@dataclass(frozen=True)
class PlaneMapsRequest:
    """The parameters of a plane's metric maps: output pixel ``(c, r)`` shows plane point
    ``(X0 + c s, Y0 + r s)`` (mm) for ``mm_per_pixel`` s and ``region`` (X0, Y0, X1, Y1)."""

    mm_per_pixel: float
    region: tuple[float, float, float, float]
    map_type: ServedMapType

    def checked_size(self, max_pixels: int) -> tuple[int, int]:
        """``(width, height)``: round((X1 - X0) / s) by round((Y1 - Y0) / s)
        (:func:`calib.planes.metric_size`).

        Raises:
            TooLargeError: over ``max_pixels`` (``UNDISTORT_MAX_MAP_PIXELS``) or
                :data:`calib.maps.MAX_SIDE` a side, naming the setting.
            InvalidParameterError: a region under one pixel.
        """
        try:
            return metric_size(self.mm_per_pixel, self.region, max_pixels)
        except InputTooLargeError as exc:
            raise TooLargeError(f"{exc} (UNDISTORT_MAX_MAP_PIXELS)") from exc

    def token(self) -> str:
        region = ",".join(repr(float(v)) for v in self.region)
        return f"plane;s={float(self.mm_per_pixel)!r};r={region};{self.map_type}"


@dataclass(frozen=True)
class CachedPlaneMaps:
    etag: str
    version: int
    tables: RemapTables
    npz: bytes

    @property
    def nbytes(self) -> int:
        arrays = [self.tables.map1, self.tables.map2]
        return len(self.npz) + sum(a.nbytes for a in arrays if a is not None)


def plane_npz_bytes(tables: RemapTables, request: PlaneMapsRequest) -> bytes:
    """The body of ``GET planes/{name}/maps``: those of ``GET maps`` (``camera_matrix`` the
    output's pixel-to-plane matrix, mm), with ``mm_per_pixel`` and ``region``."""
    return npz_bytes(
        tables,
        mm_per_pixel=np.float64(request.mm_per_pixel),
        region=np.asarray(request.region, dtype=np.float64),
    )


#: What a map build holds while it runs, per pixel: the tables and the .npz body, with
#: a margin over what was measured (docs/benchmarks.md, "Figures behind the code").
MAP_BUILD_BYTES_PER_PIXEL = 24


#: Parsed profiles and new camera matrices kept (each is small).
PROFILES_KEPT, FRAMES_KEPT = 1024, 4096


class MapsService:
    def __init__(
        self,
        store: Store,
        cache_bytes: int,
        max_map_pixels: int,
        budget: ByteBudget | None = None,
    ) -> None:
        self.store = store
        self.max_map_pixels = max_map_pixels
        self.budget = budget or ByteBudget(2**62, 0, 0.0)
        self.cache: BoundedLRU[CachedMaps | CachedPlaneMaps] = BoundedLRU(
            cache_bytes, lambda m: m.nbytes
        )
        #: Parsed profiles by content, and new camera matrices by (content, size, alpha).
        #: Each parsed profile with the warnings of what in it fails the import's checks.
        self._profiles: BoundedLRU[tuple[Profile, tuple[str, ...]]] = BoundedLRU(PROFILES_KEPT)
        self._frames: BoundedLRU[np.ndarray] = BoundedLRU(FRAMES_KEPT)

    def profile(self, camera_id: str, version: int | None = None) -> tuple[ProfileVersion, Profile]:
        """The stored version record and its parsed profile (as it can be served:
        :func:`calib.profiles.plausible.stored_profile`, see :meth:`parsed`)."""
        record = self.store.get_profile(camera_id, version)
        return record, self.parsed(record)[0]

    def parsed(self, record: ProfileVersion) -> tuple[Profile, tuple[str, ...]]:
        """A stored version's profile as it is served, and the warnings of what in it fails
        the checks of an import (stored before them): that part is left out."""
        parsed, _ = self._profiles.get_or_build(
            record.sha256, lambda: stored_profile(record.document)
        )
        return parsed

    def frame(
        self,
        record: ProfileVersion,
        profile: Profile,
        size: tuple[int, int],
        alpha: float | None,
        camera_matrix: list[list[float]] | None = None,
    ) -> tuple[Intrinsics, np.ndarray]:
        """The raw camera at ``size`` and the new camera matrix of its undistorted pixels.

        The same matrix ``GET maps`` with this size and ``alpha`` uses (its
        ``camera_matrix``): ``alpha`` as in :func:`calib.maps.optimal_new_camera`,
        an explicit ``camera_matrix``, or with neither the raw camera's own.
        """
        K = profile.intrinsics_for(*size)
        if camera_matrix is not None:
            if alpha is not None:
                raise UnprocessableError("give either alpha or camera_matrix, not both")
            P = np.asarray(camera_matrix, dtype=np.float64)
            if not (P[2] == [0.0, 0.0, 1.0]).all() or P[0, 0] <= 0 or P[1, 1] <= 0:
                raise UnprocessableError(
                    "camera_matrix must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]] with fx, fy > 0"
                )
            return K, P
        if alpha is None:
            return K, K.K
        key = (record.sha256, size, float(alpha))
        cached, _ = self._frames.get_or_build(
            key, lambda: optimal_new_camera(K, profile.model, size, alpha)[0]
        )
        return K, cached

    def etag(self, record: ProfileVersion, request: MapsRequest, fmt: MapsFormat = "npz") -> str:
        """The ETag of one representation of these maps (the .npz one's is as before formats)."""
        suffix = "" if fmt == "npz" else f";{fmt}"
        text = f"{record.sha256};{request.token()}{suffix}"
        return f'"v{record.version}-{hashlib.sha256(text.encode()).hexdigest()[:24]}"'

    def maps(
        self, record: ProfileVersion, profile: Profile, request: MapsRequest
    ) -> tuple[CachedMaps, bool]:
        """The maps for ``request`` and whether they came from the cache."""
        pixels = request.width * request.height
        if pixels > self.max_map_pixels:
            raise UnprocessableError(
                f"map {request.width}x{request.height} ({pixels} pixels) is over the limit of "
                f"{self.max_map_pixels} pixels"
            )
        key = (record.sha256, request.token())

        def build() -> CachedMaps:
            with self.budget.reserve(pixels * MAP_BUILD_BYTES_PER_PIXEL, f"map {request.token()}"):
                return built()

        def built() -> CachedMaps:
            tables = build_maps(
                profile.intrinsics_for(request.width, request.height),
                profile.model,
                (request.width, request.height),
                alpha=request.alpha,
                direction=request.direction,
                map_type=request.map_type,
                valid=False,  # the mask is not served (the ROI comes from the valid region)
            )
            return CachedMaps(
                self.etag(record, request), record.version, tables, npz_bytes(tables), request,
                self.etag(record, request, "bin"),
            )  # fmt: skip

        found, hit = self.cache.get_or_build(key, build)
        assert isinstance(found, CachedMaps)  # the keys of plane maps are of another shape
        return found, hit

    def plane_etag(
        self, record: ProfileVersion, plane: StoredPlane, request: PlaneMapsRequest
    ) -> str:
        """The ETag of a plane's metric maps: the profile's, the plane's and the request's."""
        text = f"{record.sha256};{plane.sha256};{request.token()}"
        return f'"v{record.version}-p-{hashlib.sha256(text.encode()).hexdigest()[:24]}"'

    def plane_maps(
        self,
        record: ProfileVersion,
        profile: Profile,
        plane: StoredPlane,
        request: PlaneMapsRequest,
    ) -> tuple[CachedPlaneMaps, bool]:
        """The metric maps of ``plane`` for ``request`` and whether they came from the cache.

        Raises:
            TooLargeError: a map over ``max_map_pixels`` (or a side over what
                ``cv2.remap`` takes), naming the setting, before anything is built.
        """
        width, height = request.checked_size(self.max_map_pixels)
        pixels = width * height
        key = (record.sha256, plane.sha256, request.token())

        def build() -> CachedPlaneMaps:
            with self.budget.reserve(
                pixels * MAP_BUILD_BYTES_PER_PIXEL, f"plane map {width}x{height}"
            ):
                tables = metric_maps(
                    profile, Plane.from_dict(plane.document), request.mm_per_pixel,
                    request.region, request.map_type, valid=False, max_pixels=pixels,
                )  # fmt: skip
                return CachedPlaneMaps(
                    self.plane_etag(record, plane, request), record.version, tables,
                    plane_npz_bytes(tables, request),
                )  # fmt: skip

        found, hit = self.cache.get_or_build(key, build)
        assert isinstance(found, CachedPlaneMaps)
        return found, hit

    def stats(self) -> tuple[int, int, int, int]:
        c = self.cache
        return c.hits, c.misses, c.size, len(c)
