"""The web pages: ``GET /`` (the cameras) and ``GET /ui/cameras/{id}`` (one camera).

Server-rendered HTML (the Jinja2 templates of ``service/web/templates``, through
:mod:`service.web.render`, autoescaped) with a little inline script that calls the
JSON API (create a camera, activate a version, upload images and poll the job).
The routes gather the data; the templates say how it looks. They are not part
of the API schema.
"""

from __future__ import annotations

from typing import Any
from urllib.parse import quote, urlencode

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from calib.errors import CalibError
from calib.jsonsafe import finite_or_none
from calib.models.keys import model_key_choices
from calib.planes import Plane
from calib.profiles import Profile
from calib.targets import DEFAULT_DICTIONARY, DICTIONARIES, TARGETS
from service.api import report
from service.api.params import CameraPath
from service.api.rules import WEB_PAGE
from service.auth import Tokens
from service.deps import MapsDep, SettingsDep, StoreDep
from service.diffs import version_diff
from service.errors import NotFoundError
from service.handlers import public_detail
from service.maps_service import MapsService
from service.records import Camera, Job, ProfileVersion, StoredPlane, StoredVerification
from service.settings import Settings
from service.web import render

router = APIRouter(include_in_schema=False, dependencies=[WEB_PAGE])

#: The camera page lists this many drift checks, version differences and calibrations at most.
MAX_CHECKS_SHOWN = 20
MAX_DIFFS_SHOWN = 20
MAX_JOBS_SHOWN = 10

#: The model choices of the upload form, the default first.
MODEL_CHOICES = tuple(model_key_choices())


def _logout(settings: Settings) -> bool:
    """Whether the pages show "log out" (the service has tokens, so there is a login)."""
    return Tokens.from_settings(settings).any


def _served(record: ProfileVersion, maps: MapsService) -> tuple[Profile | None, tuple[str, ...]]:
    """A stored version's profile as it is served and its warnings (None: no profile at all)."""
    try:
        return maps.parsed(record)
    except CalibError as exc:
        return None, (f"not a profile: {exc}",)


def _quality(profile: Profile | None) -> tuple[str, str]:
    """``(model, RMS)`` of a stored profile, for the tables (its quality checked)."""
    if profile is None:
        return "?", "–"
    fit, rms = profile.quality.get("fit"), finite_or_none(profile.quality.get("rms"))
    return str(fit or profile.model.id), "–" if rms is None else f"{rms:.4f}"


def _camera_url(camera_id: str) -> str:
    return router.url_path_for("camera_page", camera_id=quote(camera_id))


@router.get("/", response_class=HTMLResponse)
def cameras_page(store: StoreDep, maps: MapsDep, settings: SettingsDep) -> HTMLResponse:
    """Every camera with its active version (model, RMS, the quality gate's verdict, when it
    was made) and its last drift check."""
    cameras = []
    for camera in store.list_cameras():
        model, rms, created = "–", "–", "–"
        verdict: dict[str, Any] = {"status": "–", "reasons": []}
        if camera.active_version is not None:
            active = store.get_profile(camera.id)
            profile = _served(active, maps)[0]
            model, rms = _quality(profile)
            verdict, created = _verdict_of(profile), f"{active.created_at:%Y-%m-%d %H:%M}"
        checks = store.list_verifications(camera.id, 1)
        cameras.append(
            {
                "id": camera.id,
                "url": _camera_url(camera.id),
                "description": camera.description,
                "active_version": camera.active_version or "–",
                "model": model,
                "rms": rms,
                "verdict": verdict["status"],
                "created": created,
                "check": _check_row(checks[0]) if checks else None,
                "versions": camera.versions,
            }
        )
    return render.page(
        "cameras.html", "undistort: cameras", logout=_logout(settings), cameras=cameras
    )


@router.get("/ui/cameras/{camera_id}", response_class=HTMLResponse)
def camera_page(
    camera_id: CameraPath, store: StoreDep, maps: MapsDep, settings: SettingsDep
) -> HTMLResponse:
    """One camera: its versions (activate one) with what each changed against the version
    it replaced, its drift checks, its measurement planes, its report, maps to download, and an upload form that
    starts a calibration and shows its progress."""
    camera = store.get_camera(camera_id)
    versions = store.list_versions(camera_id)
    changes, heatmap_query = _changes(camera, versions, maps)
    report_url = (
        None
        if camera.active_version is None
        else report.router.url_path_for("get_report", camera_id=quote(camera.id))
        + f"?version={camera.active_version}"
    )
    return render.page(
        "camera.html",
        f"undistort: {camera.id}",
        logout=_logout(settings),
        camera=camera,
        base=f"/cameras/{quote(camera.id)}",
        versions=[_version_row(v, maps) for v in reversed(versions)],
        changes=changes,
        heatmap_query=heatmap_query,
        checks=[_check_row(c) for c in store.list_verifications(camera_id, MAX_CHECKS_SHOWN)],
        planes=[_plane_row(p, camera.active_version) for p in store.list_planes(camera_id)],
        jobs=[
            _job_row(j)
            for j in store.list_calibrations(camera_id, MAX_JOBS_SHOWN, newest_first=True)
        ],
        models=MODEL_CHOICES,
        targets=TARGETS,
        dictionaries=DICTIONARIES,
        default_dictionary=DEFAULT_DICTIONARY,
        report_url=report_url,
    )


def _verdict_of(profile: Profile | None) -> dict[str, Any]:
    """The quality gate's verdict a stored profile records (status and reasons; its shape
    checked by :func:`calib.profiles.plausible.quality_problem` when it was read)."""
    verdict = {} if profile is None else profile.quality.get("verdict") or {}
    reasons = sorted(verdict.get("reasons", []), key=lambda r: r["level"] != "fail")
    return {"status": str(verdict.get("status", "–")), "reasons": reasons}


def _version_row(v: ProfileVersion, maps: MapsService) -> dict[str, Any]:
    profile, warnings = _served(v, maps)
    model, rms = _quality(profile)
    return {
        "verdict": _verdict_of(profile),
        "warnings": list(warnings),
        "version": v.version,
        "active": v.active,
        "rejected": v.rejected,
        "created": f"{v.created_at:%Y-%m-%d %H:%M:%S}",
        "source": v.source,
        "model": model,
        "rms": rms,
        "query": urlencode({"version": v.version}),
        "maps_query": urlencode({"version": v.version, "map_type": "fixed16", "alpha": 0}),
    }


def _changes(
    camera: Camera, versions: list[ProfileVersion], maps: MapsService
) -> tuple[list[dict[str, Any]], str]:
    """Each version's projection difference to the version it replaced (newest first), and
    the query of the heatmap of the newest one the quality gate did not reject (a rejected
    version never replaced anything on the line)."""
    rows: list[dict[str, Any]] = []
    newest: ProfileVersion | None = None
    for v in reversed(versions[-MAX_DIFFS_SHOWN:]):
        if v.previous_version is None:
            continue
        if not v.rejected:
            newest = newest or v
        row: dict[str, Any] = {
            "version": v.version,
            "rejected": v.rejected,
            "previous": v.previous_version,
            "query": urlencode({"from": v.previous_version, "to": v.version}),
            "error": None,
        }
        try:
            _, _, diff = version_diff(maps, camera.id, v.version, v.previous_version)
        except (CalibError, NotFoundError) as exc:
            row["error"] = str(exc)
        else:
            whole = diff.stats()
            covered = diff.stats(diff.covered) if diff.covered.any() else None
            row.update(
                median=_px_cell(whole["median"]),
                max=_px_cell(whole["max"]),
                covered_median=_px_cell(covered["median"] if covered else None),
                covered_max=_px_cell(covered["max"] if covered else None),
            )
        rows.append(row)
    if newest is None:
        return [], ""
    return rows, urlencode({"from": newest.previous_version, "to": newest.version})


def _px_cell(value: float | None) -> str:
    return "–" if value is None else f"{value:.3g} px"


def _job_row(job: Job) -> dict[str, Any]:
    """A calibration job of the camera page (a failed one stays listed with its error)."""
    return {
        "id": job.id,
        "created": f"{job.created_at:%Y-%m-%d %H:%M:%S}",
        "status": job.status,
        "model": job.options.get("model", "?"),
        "inputs": len(job.inputs),
        "version": job.profile_version or "–",
        "error": None if job.error is None else public_detail(job.error),
    }


def _check_row(c: StoredVerification) -> dict[str, Any]:
    worst = c.result.get("worst") or {}
    return {
        "id": c.id,
        "created": f"{c.created_at:%Y-%m-%d %H:%M:%S}",
        "version": c.profile_version,
        "verdict": c.verdict,
        "rms": f"{c.rms:.4f}",
        "threshold": "model" if c.max_rms_px is None else f"{c.max_rms_px:g}",
        "worst": _px_cell(worst.get("px")),
        "where": f"{worst.get('view', '?')} #{worst.get('index', '?')}",
        "input_kind": c.input_kind,
    }


#: The width in pixels of the metric maps a plane's row of the camera page links to.
PLANE_MAP_WIDTH = 1000


def _plane_row(p: StoredPlane, active: int | None) -> dict[str, Any]:
    """A measurement plane of the camera page: its pose's quality, the last change, and
    metric maps of the rectangle its target covered (:data:`PLANE_MAP_WIDTH` pixels wide)."""
    plane = Plane.from_dict(p.document)
    x0, y0, x1, y1 = plane.extent
    last = p.history[-1] if p.history else None
    change = None if last is None else last.get("change")
    moved = None if not isinstance(change, dict) else change.get("max_mm")
    query = {
        "mm_per_pixel": f"{(x1 - x0) / PLANE_MAP_WIDTH:.6g}",
        "region": f"{x0:g},{y0:g},{x1:g},{y1:g}",
    }
    return {
        "name": p.name,
        "url": quote(p.name),
        "version": p.profile_version,
        "current": p.profile_version == active,
        "failure": p.failure,
        "thickness": f"{plane.thickness:g}",
        "rms": f"{plane.rms_px:.3f}",
        "points": plane.n_points,
        "region": f"{x0:g}, {y0:g} – {x1:g}, {y1:g}",
        "ambiguity": plane.ambiguity,
        "changed": "–"
        if last is None
        else f"v{last['from_version']} → v{last['version']}"
        + ("" if moved is None else f": {moved:.3g} mm"),
        "updated": f"{p.updated_at:%Y-%m-%d %H:%M:%S}",
        "maps_query": urlencode(query),
    }
