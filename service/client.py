"""A Python client for the inspection line: httpx and numpy only (no FastAPI).

Example::

    from service.client import UndistortClient
    import cv2

    client = UndistortClient("http://127.0.0.1:8000", cache_dir="~/.cache/undistort")
    map1, map2, camera_matrix, roi = client.maps("line3-cam1", 1920, 1080)
    corrected = cv2.remap(raw, map1, map2, cv2.INTER_LINEAR)

``maps`` revalidates with ``If-None-Match``: a 304 costs no download, and with a
``cache_dir`` the last maps survive a restart of the line process. Each cache entry is
one file, the binary maps body as served (tables, ETag and a CRC-32; written to a
temporary file and renamed), so a torn or corrupted entry is noticed and downloaded
again, never used. While the service cannot be reached (connection refused, timeout,
a cut transfer, a 5xx) ``maps`` returns the cached maps of the request with a
:class:`StaleMapsWarning` naming their profile version (``offline_fallback=False``
turns that off); a 401, 403 or 404 is always raised.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import tempfile
import time
import warnings
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from numpy.typing import ArrayLike, NDArray

from service import maps_format

Maps = tuple[NDArray[Any], NDArray[Any], NDArray[np.float64], tuple[int, int, int, int]]


#: Seconds before the first poll of a job (then doubling up to the ``poll`` argument).
FIRST_POLL = 0.05


class UndistortError(RuntimeError):
    """An error answer of the service: its status, error code and detail."""

    def __init__(self, status: int, code: str, detail: str) -> None:
        super().__init__(f"{status} {code}: {detail}")
        self.status, self.code, self.detail = status, code, detail


class ServiceUnreachableError(UndistortError):
    """The service could not be reached and no verified cached maps of the request were there
    (status 0, code ``unreachable``)."""

    def __init__(self, detail: str) -> None:
        super().__init__(0, "unreachable", detail)


class StaleMapsWarning(UserWarning):
    """Cached maps returned because the service could not be reached."""


class JobFailedError(UndistortError):
    """A job that ended otherwise than succeeded (failed, cancelled); ``job`` is its
    final state."""

    code = "job_failed"

    def __init__(self, job: dict[str, Any]) -> None:
        super().__init__(200, self.code, str(job.get("error")))
        self.job = job
        # the answer was a 200 (the job's state): the message is the job's, not an HTTP error's
        RuntimeError.__init__(
            self, f"{self.what} {job.get('id', '?')} {job.get('status', 'ended')}: {self.detail}"
        )

    #: What the message calls the job.
    what = "job"


class CalibrationFailedError(JobFailedError):
    """A calibration job that ended failed; ``job`` is its final state."""

    code = "calibration_failed"
    what = "calibration"


class VerificationFailedError(JobFailedError):
    """A queued verification that ended without a check (say no board was found).

    A check whose verdict is ``fail`` is not an error: it is the answer."""

    code = "verification_failed"
    what = "verification"


class UndistortClient:
    """Talk to an undistort service.

    Args:
        base_url: e.g. ``http://127.0.0.1:8000``.
        token: bearer token (``UNDISTORT_API_TOKENS`` / ``UNDISTORT_READ_TOKENS``).
        cache_dir: where the last maps of each request are kept with their ETag.
        timeout: seconds per request.
        offline_fallback: while the service cannot be reached, return the cached maps of a
            request (with a :class:`StaleMapsWarning`) instead of raising.
    """

    def __init__(
        self,
        base_url: str,
        token: str | None = None,
        cache_dir: str | os.PathLike[str] | None = None,
        timeout: float = 60.0,
        transport: httpx.BaseTransport | None = None,
        offline_fallback: bool = True,
    ) -> None:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(
            base_url=base_url.rstrip("/"), headers=headers, timeout=timeout, transport=transport
        )
        self.cache_dir = Path(cache_dir).expanduser() if cache_dir is not None else None
        self.offline_fallback = offline_fallback
        self._maps: dict[str, maps_format.MapsFile] = {}
        #: How many ``maps`` calls downloaded a body (the rest were 304s or the cache).
        self.downloads = 0
        #: Where the last ``maps`` came from: ``server``, ``revalidated`` (304) or ``offline``.
        self.maps_source = ""

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> UndistortClient:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- plumbing -----------------------------------------------------------------
    def _request(self, method: str, url: str, **kw: Any) -> httpx.Response:
        r = self._http.request(method, url, **kw)
        if r.status_code >= 400:
            try:
                body = r.json()
                code, detail = str(body["error"]), str(body["detail"])
            except (ValueError, KeyError, TypeError):
                code, detail = "error", r.text[:500]
            raise UndistortError(r.status_code, code, detail)
        return r

    def _json(self, method: str, url: str, **kw: Any) -> Any:
        return self._request(method, url, **kw).json()

    # -- cameras and profiles --------------------------------------------------------
    def create_camera(self, camera_id: str, description: str = "") -> dict[str, Any]:
        return dict(
            self._json("POST", "/cameras", json={"id": camera_id, "description": description})
        )

    def camera(self, camera_id: str) -> dict[str, Any]:
        return dict(self._json("GET", f"/cameras/{camera_id}"))

    def profile(self, camera_id: str, version: int | None = None) -> dict[str, Any]:
        params = {"version": version} if version is not None else {}
        return dict(self._json("GET", f"/cameras/{camera_id}/profile", params=params))

    def put_profile(self, camera_id: str, document: str | bytes) -> dict[str, Any]:
        return dict(self._json("PUT", f"/cameras/{camera_id}/profile", content=document))

    def activate(self, camera_id: str, version: int) -> dict[str, Any]:
        return dict(
            self._json("POST", f"/cameras/{camera_id}/profile/activate", json={"version": version})
        )

    # -- maps ---------------------------------------------------------------------------
    def maps(
        self,
        camera_id: str,
        width: int,
        height: int,
        alpha: float | None = 0.0,
        map_type: str = "fixed16",
        version: int | None = None,
        direction: str = "undistort",
    ) -> Maps:
        """``(map1, map2, camera_matrix, roi)`` for ``cv2.remap``, revalidated by ETag.

        Returns the kept maps when the service answers 304 Not Modified, or (with a
        :class:`StaleMapsWarning`) when it cannot be reached; raises
        :class:`ServiceUnreachableError` when it cannot and no verified copy is kept.
        """
        params: dict[str, Any] = {
            "width": width,
            "height": height,
            "map_type": map_type,
            "direction": direction,
        }
        if alpha is not None:
            params["alpha"] = alpha
        if version is not None:
            params["version"] = version
        key = hashlib.sha256(
            json.dumps([str(self._http.base_url), camera_id, params], sort_keys=True).encode()
        ).hexdigest()[:32]
        kept = self._maps.get(key) or self._load_cached(key)
        headers = {"Accept": maps_format.MEDIA_TYPE}
        if kept:
            headers["If-None-Match"] = kept.etag
        url = f"/cameras/{camera_id}/maps"
        try:
            r = self._request("GET", url, params={**params, "format": "bin"}, headers=headers)
            if r.status_code == 304 and kept:
                self.maps_source = "revalidated"
                return _tuple(kept)
            got = maps_format.decode(r.content)
        except httpx.TransportError as exc:
            return self._offline(kept, f"{type(exc).__name__}: {exc}")
        except maps_format.MapsFormatError as exc:
            return self._offline(kept, f"the service sent damaged maps: {exc}")
        except UndistortError as exc:
            if exc.status < 500:
                raise  # 401, 403, 404, 422: never answered from the cache
            return self._offline(kept, str(exc))
        self.downloads += 1
        self.maps_source = "server"
        self._maps[key] = got
        self._store_cached(key, r.content)
        return _tuple(got)

    def _offline(self, kept: maps_format.MapsFile | None, reason: str) -> Maps:
        """The kept maps, with a warning, while the service cannot be reached."""
        if kept is None or not self.offline_fallback:
            why = "the offline fallback is off" if kept else "no cached maps of this request"
            raise ServiceUnreachableError(f"{self._http.base_url}: {reason}; {why}")
        warnings.warn(
            f"the service at {self._http.base_url} is unreachable ({reason}); using the cached "
            f"maps of profile version {kept.version} (ETag {kept.etag})",
            StaleMapsWarning,
            stacklevel=3,
        )
        self.maps_source = "offline"
        return _tuple(kept)

    def _load_cached(self, key: str) -> maps_format.MapsFile | None:
        """The verified cache entry of ``key``; a torn or corrupted one is ignored (and removed)."""
        if self.cache_dir is None:
            return None
        path = self.cache_dir / f"{key}.umaps"
        try:
            entry = maps_format.decode(path.read_bytes())
        except FileNotFoundError:
            return None
        except (OSError, maps_format.MapsFormatError) as exc:
            warnings.warn(f"ignoring the damaged cache entry {path}: {exc}", stacklevel=3)
            return None
        self._maps[key] = entry
        return entry

    def _store_cached(self, key: str, body: bytes) -> None:
        """The body as one file, written whole to a temporary file and renamed over the entry."""
        if self.cache_dir is None:
            return
        self.cache_dir.mkdir(parents=True, exist_ok=True)
        path = self.cache_dir / f"{key}.umaps"
        fd, tmp = tempfile.mkstemp(dir=self.cache_dir, prefix=f"{path.name}.", suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(body)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise

    # -- points and images ----------------------------------------------------------------
    def undistort_points(
        self,
        camera_id: str,
        points: ArrayLike,
        output: str = "pixels",
        version: int | None = None,
        alpha: float | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Undistorted points ``(N, 2)`` (NaN where not valid) and the valid mask; pixels of
        the camera matrix of the maps with the same ``alpha``."""
        extra = {"output": output}
        return self._points("undistort-points", camera_id, points, extra, version, alpha)

    def distort_points(
        self,
        camera_id: str,
        points: ArrayLike,
        input: str = "pixels",
        version: int | None = None,
        alpha: float | None = None,
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Distorted pixels ``(N, 2)`` of undistorted points (NaN where not valid) and the mask."""
        return self._points("distort-points", camera_id, points, {"input": input}, version, alpha)

    def _points(
        self,
        route: str,
        camera_id: str,
        points: ArrayLike,
        extra: dict[str, str],
        version: int | None,
        alpha: float | None,
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        given = (("version", version), ("alpha", alpha))
        params = {name: value for name, value in given if value is not None}
        body = self._json(
            "POST",
            f"/cameras/{camera_id}/{route}",
            json={"points": pts.tolist(), **extra},
            params=params,
        )
        return _point_rows(body["points"]), np.asarray(body["valid"], dtype=bool)

    def undistort_image(
        self,
        camera_id: str,
        image: bytes,
        content_type: str = "image/jpeg",
        alpha: float | None = None,
        interpolation: str = "linear",
        format: str | None = None,
        version: int | None = None,
    ) -> bytes:
        """The corrected image, encoded (JPEG for a JPEG unless ``format`` says otherwise)."""
        params: dict[str, Any] = {"interpolation": interpolation}
        for name, value in (("alpha", alpha), ("format", format), ("version", version)):
            if value is not None:
                params[name] = value
        return self._post_image(f"/cameras/{camera_id}/undistort", image, content_type, params)

    def _post_image(
        self, url: str, image: bytes, content_type: str, params: dict[str, Any]
    ) -> bytes:
        headers = {"Content-Type": content_type}
        return self._request("POST", url, content=image, params=params, headers=headers).content

    # -- measurement planes -------------------------------------------------------------------
    def create_plane(
        self,
        camera_id: str,
        name: str,
        image: str | os.PathLike[str] | tuple[str, bytes] | None = None,
        pattern: str | None = None,
        square_size: float | None = None,
        *,
        points: str | os.PathLike[str] | tuple[str, bytes] | None = None,
        thickness: float = 0.0,
        max_rms_px: float | None = None,
        target: str = "chessboard",
        marker_size: float | None = None,
        dictionary: str | None = None,
        legacy: bool = False,
    ) -> dict[str, Any]:
        """Estimate the plane ``name`` from one view of a target lying on it (an ``image``
        with its target, or a one-view ``points`` file), with ``thickness`` (mm) from the
        target's face to the plane; creates it or replaces the plane of that name.

        Raises:
            UndistortError: 422 when the view gives no pose (the detail names the reason).
        """
        form: dict[str, str] = {"name": name, "thickness": str(thickness)}
        if points is not None:
            files = _files("points", [points])
        else:
            if image is None or pattern is None or square_size is None:
                raise ValueError("give an image with pattern and square_size, or points")
            files = _files("image", [image])
            form.update(_target_form(target, pattern, square_size, marker_size, dictionary, legacy))
        if max_rms_px is not None:
            form["max_rms_px"] = str(max_rms_px)
        return dict(self._json("POST", f"/cameras/{camera_id}/planes", files=files, data=form))

    def planes(self, camera_id: str) -> list[dict[str, Any]]:
        return list(self._json("GET", f"/cameras/{camera_id}/planes"))

    def plane(self, camera_id: str, name: str) -> dict[str, Any]:
        """One plane: pose, RMS, uncertainty, profile version and history."""
        return dict(self._json("GET", f"/cameras/{camera_id}/planes/{name}"))

    def delete_plane(self, camera_id: str, name: str) -> None:
        self._request("DELETE", f"/cameras/{camera_id}/planes/{name}")

    def plane_maps(
        self,
        camera_id: str,
        name: str,
        mm_per_pixel: float,
        region: tuple[float, float, float, float],
        map_type: str = "float32",
    ) -> tuple[NDArray[Any], NDArray[Any]]:
        """``(map1, map2)`` for ``cv2.remap``: output pixel ``(c, r)`` shows plane point
        ``(X0 + c s, Y0 + r s)`` mm of ``region`` ``(X0, Y0, X1, Y1)`` at ``mm_per_pixel`` s."""
        r = self._request(
            "GET",
            f"/cameras/{camera_id}/planes/{name}/maps",
            params=_plane_params(mm_per_pixel, region, map_type=map_type),
        )
        with np.load(io.BytesIO(r.content)) as npz:
            return npz["map1"], npz["map2"]

    def plane_points(
        self,
        camera_id: str,
        name: str,
        points: ArrayLike,
        direction: str = "undistort",
        sigma: bool = True,
    ) -> tuple[NDArray[np.float64], NDArray[np.float64] | None, NDArray[np.bool_]]:
        """Raw pixels to plane points in mm (``direction`` distort: mm to raw pixels):
        ``(points, sigma, valid)``, NaN where not valid; ``sigma`` (1 sigma per
        coordinate) is None when not asked for."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
        body = self._json(
            "POST",
            f"/cameras/{camera_id}/planes/{name}/points",
            json={"points": pts.tolist(), "direction": direction, "sigma": sigma},
        )
        s = None if body["sigma"] is None else _point_rows(body["sigma"])
        return _point_rows(body["points"]), s, np.asarray(body["valid"], dtype=bool)

    def plane_image(
        self,
        camera_id: str,
        name: str,
        image: bytes,
        mm_per_pixel: float,
        region: tuple[float, float, float, float],
        content_type: str = "image/png",
        interpolation: str = "linear",
        format: str | None = None,
    ) -> bytes:
        """A raw image corrected onto ``region`` of the plane at ``mm_per_pixel``, encoded."""
        extra = {"interpolation": interpolation} | ({} if format is None else {"format": format})
        params = _plane_params(mm_per_pixel, region, **extra)
        return self._post_image(
            f"/cameras/{camera_id}/planes/{name}/image", image, content_type, params
        )

    # -- calibration ------------------------------------------------------------------------
    def calibrate(
        self,
        camera_id: str,
        images: Iterable[str | os.PathLike[str] | tuple[str, bytes]],
        pattern: str,
        square_size: float,
        model: str | None = None,
        segments: int | None = None,
        progress: Callable[[dict[str, Any]], None] | None = None,
        timeout: float = 1800.0,
        poll: float = 0.5,
        *,
        target: str = "chessboard",
        marker_size: float | None = None,
        dictionary: str | None = None,
        legacy: bool = False,
    ) -> dict[str, Any]:
        """Upload images, wait for the job, return its final state.

        Args:
            images: paths, or ``(name, bytes)`` pairs.
            model, segments: the model key and its segments; None leaves them to the
                service (its default model, ``piecewise`` with 2 segments).
            progress: called with the job's ``progress`` on every poll.
            target, marker_size, dictionary, legacy: the target (``chessboard``,
                ``charuco``, ``circles``, ``acircles``); ChArUco's marker side, dictionary
                name and whether the board has OpenCV's layout before 4.6.

        Raises:
            UndistortError: the request was refused.
            CalibrationFailedError: the job failed (its error is the detail).
            TimeoutError: the job did not finish within ``timeout`` seconds.
        """
        form = _target_form(target, pattern, square_size, marker_size, dictionary, legacy)
        if model is not None:
            form["model"] = model
        if segments is not None:
            form["segments"] = str(segments)
        cid = self._json(
            "POST", f"/cameras/{camera_id}/calibrations", files=_files("images", images), data=form
        )["calibration_id"]
        return self.wait(cid, progress, timeout, poll)

    def wait(
        self,
        calibration_id: str,
        progress: Callable[[dict[str, Any]], None] | None = None,
        timeout: float = 1800.0,
        poll: float = 0.5,
    ) -> dict[str, Any]:
        """Poll a calibration until it has succeeded (returned) or ended otherwise (failed,
        cancelled: raised)."""
        url = f"/calibrations/{calibration_id}"
        return self._poll(url, CalibrationFailedError, progress, timeout, poll)

    def _poll(
        self,
        url: str,
        failed: type[JobFailedError],
        progress: Callable[[dict[str, Any]], None] | None,
        timeout: float,
        poll: float,
    ) -> dict[str, Any]:
        """GET a job's ``url`` until it has succeeded (returned) or ended otherwise (raised).

        The first polls come quickly (from :data:`FIRST_POLL` s, doubling up to ``poll``),
        so that a job of a second shows its stages; ``progress`` is called whenever the
        job's progress changed (and always with the last one).
        """
        deadline = time.monotonic() + timeout
        wait, seen = min(FIRST_POLL, poll), None
        while True:
            job = dict(self._json("GET", url))
            if progress is not None and job.get("progress") not in (None, seen):
                seen = job["progress"]
                progress(seen)
            if job["status"] == "succeeded":
                return job
            if job["status"] not in ("queued", "running"):
                raise failed(job)
            if time.monotonic() > deadline:
                raise TimeoutError(f"{url} not finished after {timeout}s")
            time.sleep(wait)
            wait = min(2 * wait, poll)

    # -- verification -----------------------------------------------------------------------
    def verify(
        self,
        camera_id: str,
        images: Iterable[str | os.PathLike[str] | tuple[str, bytes]] = (),
        pattern: str | None = None,
        square_size: float | None = None,
        *,
        points: str | os.PathLike[str] | tuple[str, bytes] | None = None,
        max_rms_px: float | None = None,
        alpha: float | None = None,
        version: int | None = None,
        target: str = "chessboard",
        marker_size: float | None = None,
        dictionary: str | None = None,
        legacy: bool = False,
        progress: Callable[[dict[str, Any]], None] | None = None,
        timeout: float = 1800.0,
        poll: float = 0.5,
    ) -> dict[str, Any]:
        """Check a running camera against its profile (board images, or a ``points`` file).

        A small check is answered at once; a larger one is queued by the service
        (202) and polled here until it ends. Either way the stored check is
        returned: ``verdict`` (``pass``/``fail``/``inconclusive``) by ``rule``
        (``model``: against what the profile's calibration predicts, at false-alarm
        probability ``alpha``; ``max_rms``: the fixed ``max_rms_px``), ``reason``,
        ``drift``, ``rms``, ``worst``, ``per_view_rms``.

        Raises:
            UndistortError: the request was refused (413 over the service's bound, ...).
            VerificationFailedError: the queued check failed (say no board was found).
            TimeoutError: it did not finish within ``timeout`` seconds.
        """
        form: dict[str, str] = {}
        if points is not None:
            files = _files("points", [points])
        else:
            if pattern is None or square_size is None:
                raise ValueError("images need pattern and square_size")
            files = _files("images", images)
            form = _target_form(target, pattern, square_size, marker_size, dictionary, legacy)
        if max_rms_px is not None:
            form["max_rms_px"] = str(max_rms_px)
        if alpha is not None:
            form["alpha"] = str(alpha)
        if version is not None:
            form["version"] = str(version)
        r = self._request("POST", f"/cameras/{camera_id}/verify", files=files, data=form)
        if r.status_code != 202:
            return dict(r.json())
        job = self._poll(r.headers["location"], VerificationFailedError, progress, timeout, poll)
        return dict(job["verification"])


def _files(
    field: str, items: Iterable[str | os.PathLike[str] | tuple[str, bytes]]
) -> list[tuple[str, tuple[str, bytes, str]]]:
    """Paths or ``(name, bytes)`` pairs as multipart files of ``field``."""
    out = []
    for item in items:
        if isinstance(item, tuple):
            name, data = item
        else:
            path = Path(item)
            name, data = path.name, path.read_bytes()
        out.append((field, (name, data, "application/octet-stream")))
    return out


def _target_form(
    target: str,
    pattern: str,
    square_size: float,
    marker_size: float | None,
    dictionary: str | None,
    legacy: bool,
) -> dict[str, str]:
    """The form fields that describe a target (calibrations and verifications)."""
    form = {"target": target, "pattern": pattern, "square_size": str(square_size)}
    if marker_size is not None:
        form["marker_size"] = str(marker_size)
    if dictionary is not None:
        form["dictionary"] = dictionary
    if legacy:
        form["legacy"] = "true"
    return form


def _plane_params(
    mm_per_pixel: float, region: tuple[float, float, float, float], **extra: str
) -> dict[str, Any]:
    """The query of a plane's maps and image: the scale and ``X0,Y0,X1,Y1``."""
    region_text = ",".join(repr(float(v)) for v in region)
    return {"mm_per_pixel": mm_per_pixel, "region": region_text, **extra}


def _point_rows(rows: list[list[float | None]]) -> NDArray[np.float64]:
    """``(N, 2)`` points of an answer's rows, NaN for a null (not valid) one."""
    out = [[np.nan, np.nan] if p is None or p[0] is None else p for p in rows]
    return np.array(out, dtype=np.float64).reshape(-1, 2)


def _tuple(entry: maps_format.MapsFile) -> Maps:
    return entry.map1, entry.map2, entry.camera_matrix, entry.roi
