"""The web pages: ``GET /`` (the cameras) and ``GET /ui/cameras/{id}`` (one camera).

Server-rendered HTML with a little inline script that calls the JSON API
(create a camera, activate a version, upload images and poll the job). They
are not part of the API schema.
"""

from __future__ import annotations

import html
import json
from typing import Any
from urllib.parse import quote, urlencode

from fastapi import APIRouter
from fastapi.responses import HTMLResponse

from calib.detect import DEFAULT_DICTIONARY, DICTIONARIES, TARGETS
from calib.errors import CalibError
from calib.modelkeys import model_key_choices
from service.api.cameras import CameraPath
from service.api.checks import version_diff
from service.auth import Tokens
from service.deps import MapsDep, SettingsDep, StoreDep
from service.errors import NotFoundError
from service.maps_service import MapsService
from service.settings import Settings
from service.store import Camera, ProfileVersion, Verification
from service.web import templates

router = APIRouter(include_in_schema=False)

#: The camera page lists this many drift checks and version differences at most.
MAX_CHECKS_SHOWN = 20
MAX_DIFFS_SHOWN = 20

#: The model choices of the upload form, the default first.
MODEL_CHOICES = tuple(model_key_choices())


def _page(title: str, body: str, settings: Settings) -> HTMLResponse:
    logout = templates.LOGOUT_FORM if Tokens.from_settings(settings).any else ""
    return HTMLResponse(
        templates.PAGE.substitute(
            title=html.escape(title),
            style=templates.STYLE,
            body=body,
            script=templates.SCRIPT,
            logout=logout,
        )
    )


def _quality(document: str) -> tuple[str, str]:
    """``(model, RMS)`` of a stored profile document, for the tables."""
    try:
        data: dict[str, Any] = json.loads(document)
    except json.JSONDecodeError:
        return "?", "–"
    quality = data.get("quality") or {}
    model = str(quality.get("fit") or data.get("model", "?"))
    rms = quality.get("rms")
    return model, f"{rms:.4f}" if isinstance(rms, int | float) else "–"


def _camera_url(camera_id: str) -> str:
    return f"/ui/cameras/{quote(camera_id)}"


@router.get("/", response_class=HTMLResponse)
def cameras_page(store: StoreDep, settings: SettingsDep) -> HTMLResponse:
    """Every camera with its active version, model and RMS."""
    rows = []
    for camera in store.list_cameras():
        model, rms = "–", "–"
        if camera.active_version is not None:
            model, rms = _quality(store.get_profile(camera.id).document)
        e = html.escape
        rows.append(
            f'<tr><td><a href="{_camera_url(camera.id)}">{e(camera.id)}</a></td>'
            f"<td>{e(camera.description)}</td><td>{camera.active_version or '–'}</td>"
            f"<td>{e(model)}</td><td>{rms}</td><td>{camera.versions}</td></tr>"
        )
    empty = "" if rows else '<p class="muted">No cameras yet: create one below.</p>'
    body = templates.CAMERAS.substitute(rows="".join(rows), empty=empty)
    return _page("undistort: cameras", body, settings)


@router.get("/ui/cameras/{camera_id}", response_class=HTMLResponse)
def camera_page(
    camera_id: CameraPath, store: StoreDep, maps: MapsDep, settings: SettingsDep
) -> HTMLResponse:
    """One camera: its versions (activate one) with what each changed against the version
    it replaced, its drift checks, its report, maps to download, and an upload form that
    starts a calibration and shows its progress."""
    camera = store.get_camera(camera_id)
    versions = store.list_versions(camera_id)
    models = "".join(f'<option value="{m}">{m}</option>' for m in MODEL_CHOICES)
    targets = "".join(f'<option value="{t}">{t}</option>' for t in TARGETS)
    dictionaries = "".join(
        f'<option value="{d}"{" selected" if d == DEFAULT_DICTIONARY else ""}>{d}</option>'
        for d in DICTIONARIES
    )
    body = templates.CAMERA.substitute(
        camera=html.escape(camera.id),
        description=html.escape(camera.description),
        versions=_versions_table(camera, versions),
        changes=_changes_section(camera, versions, maps),
        checks=_checks_table(store.list_verifications(camera_id, MAX_CHECKS_SHOWN)),
        models=models,
        targets=targets,
        dictionaries=dictionaries,
        report=_report_section(camera),
    )
    return _page(f"undistort: {camera.id}", body, settings)


def _versions_table(camera: Camera, versions: list[ProfileVersion]) -> str:
    if not versions:
        return '<p class="muted">No profile yet: calibrate below, or PUT a profile.</p>'
    base = f"/cameras/{quote(camera.id)}"
    rows = []
    for v in reversed(versions):
        model, rms = _quality(v.document)
        query = urlencode({"version": v.version})
        maps = urlencode({"version": v.version, "map_type": "fixed16", "alpha": 0})
        if v.active:
            state = "<strong>active</strong>"
        else:
            state = (
                f'<button type="button" data-activate="{v.version}" '
                f'data-url="{base}/profile/activate">activate</button>'
            )
        rows.append(
            f'<tr{" class=active" if v.active else ""} id="version-{v.version}">'
            f"<td>{v.version}</td><td>{v.created_at:%Y-%m-%d %H:%M:%S} UTC</td>"
            f"<td>{html.escape(v.source)}</td><td>{html.escape(model)}</td><td>{rms}</td>"
            f"<td>{state}</td>"
            f'<td><a href="{base}/report?{query}">report</a> · '
            f'<a href="{base}/maps?{maps}" download="{html.escape(camera.id)}-v{v.version}-maps.npz">'
            f"maps (.npz)</a> · "
            f'<a href="{base}/profile?{query}">profile</a></td></tr>'
        )
    return (
        '<table id="versions"><thead><tr><th>version</th><th>created</th><th>source</th>'
        "<th>model</th><th>RMS (px)</th><th>state</th><th></th></tr></thead>"
        f"<tbody>{''.join(rows)}</tbody></table>"
        '<p class="muted">Maps: fixed16 tables for <code>cv2.remap</code> at the profile\'s '
        "image size, alpha 0 (every output pixel valid).</p>"
    )


def _changes_section(camera: Camera, versions: list[ProfileVersion], maps: MapsService) -> str:
    """Each version's projection difference to the version it replaced (newest first), and
    the heatmap of the newest one's."""
    rows = []
    base = f"/cameras/{quote(camera.id)}"
    newest: ProfileVersion | None = None
    for v in reversed(versions[-MAX_DIFFS_SHOWN:]):
        if v.previous_version is None:
            continue
        newest = newest or v
        try:
            _, _, diff = version_diff(maps, camera.id, v.version, v.previous_version)
        except (CalibError, NotFoundError) as exc:
            cells = f'<td colspan="3" class="muted">not comparable: {html.escape(str(exc))}</td>'
        else:
            whole = diff.stats()
            covered = diff.stats(diff.covered) if diff.covered.any() else None
            cells = (
                f"<td>{_px_cell(whole['median'])}</td><td>{_px_cell(whole['max'])}</td>"
                f"<td>{_px_cell(covered['median'] if covered else None)} / "
                f"{_px_cell(covered['max'] if covered else None)}</td>"
            )
        query = urlencode({"from": v.previous_version, "to": v.version})
        rows.append(
            f'<tr id="change-{v.version}"><td>{v.previous_version} → {v.version}</td>{cells}'
            f'<td><a href="{base}/diff?{query}">grid (JSON)</a> · '
            f'<a href="{base}/diff/heatmap?{query}">heatmap</a></td></tr>'
        )
    if not rows or newest is None:
        return ""
    query = urlencode({"from": newest.previous_version, "to": newest.version})
    return (
        "<h2>What each version changed</h2>"
        '<table id="changes"><thead><tr><th>versions</th><th>median</th><th>max</th>'
        "<th>median / max where both data are</th><th></th></tr></thead>"
        f"<tbody>{''.join(rows)}</tbody></table>"
        '<p class="muted">Pixel difference of the two calibrations\' projections after the '
        "best-fitting rotation (as mrcal-show-projection-diff).</p>"
        f'<img class="heatmap" alt="difference heatmap" src="{base}/diff/heatmap?{query}">'
    )


def _px_cell(value: float | None) -> str:
    return "–" if value is None else f"{value:.3g} px"


def _checks_table(checks: list[Verification]) -> str:
    if not checks:
        return (
            '<p class="muted">No drift checks yet: <code>POST /cameras/{id}/verify</code> with '
            "1–5 board images or a points file, or <code>undistort verify</code>.</p>"
        )
    rows = []
    for c in checks:
        worst = c.result.get("worst") or {}
        where = html.escape(f"{worst.get('view', '?')} #{worst.get('index', '?')}")
        rows.append(
            f'<tr class="{html.escape(c.verdict)}" id="check-{c.id}">'
            f"<td>{c.created_at:%Y-%m-%d %H:%M:%S} UTC</td><td>{c.profile_version}</td>"
            f"<td><strong>{html.escape(c.verdict)}</strong></td><td>{c.rms:.4f}</td>"
            f"<td>{c.max_rms_px:g}</td><td>{_px_cell(worst.get('px'))} ({where})</td>"
            f"<td>{html.escape(c.input_kind)}</td></tr>"
        )
    return (
        '<table id="checks"><thead><tr><th>time</th><th>version</th><th>verdict</th>'
        "<th>RMS (px)</th><th>threshold (px)</th><th>worst corner</th><th>input</th></tr>"
        f"</thead><tbody>{''.join(rows)}</tbody></table>"
    )


def _report_section(camera: Camera) -> str:
    if camera.active_version is None:
        return ""
    url = f"/cameras/{quote(camera.id)}/report?version={camera.active_version}"
    return (
        f'<h2>Report of version {camera.active_version}</h2><p><a href="{url}" id="report-link">'
        f'open the report on its own page</a></p><iframe class="report" src="{url}" '
        f'title="calibration report"></iframe>'
    )
