"""The page layout, style and script of the web pages (``string.Template``; every value
substituted into them is escaped by :mod:`service.web.pages`)."""

from __future__ import annotations

from string import Template

STYLE = """
body { font: 14px/1.45 system-ui, -apple-system, "Segoe UI", sans-serif; color: #1b1b1b;
       margin: 0; background: #fafafa; }
header { background: #1f2933; color: #fff; padding: 10px 24px; }
header a { color: #fff; text-decoration: none; font-weight: 600; }
header form.logout { float: right; margin: 0; }
main { max-width: 1180px; margin: 0 auto; padding: 12px 24px 48px; }
h1 { font-size: 22px; margin: 12px 0 4px; }
h2 { font-size: 17px; margin: 26px 0 8px; }
table { border-collapse: collapse; background: #fff; font-variant-numeric: tabular-nums; }
th, td { border: 1px solid #d8d8d8; padding: 4px 10px; text-align: left; }
th { background: #f0f2f4; }
tr.active td { background: #eef7ee; }
.muted { color: #666; }
form.card, section.card { background: #fff; border: 1px solid #ddd; padding: 12px 16px;
                          border-radius: 4px; max-width: 760px; }
label { display: inline-block; margin: 4px 14px 4px 0; }
input[type=text], input[type=number], select { padding: 3px 6px; }
button { padding: 4px 12px; cursor: pointer; }
progress { width: 320px; height: 14px; vertical-align: middle; }
#job-status.failed, #job-status.cancelled, .error { color: #a11; }
#job-status.succeeded { color: #0a6b35; }
iframe.report { width: 100%; height: 1400px; border: 1px solid #ddd; background: #fff; }
tr.fail td { background: #fbeaea; }
tr.pass td { background: #eef7ee; }
img.heatmap { max-width: 720px; width: 100%; border: 1px solid #ddd; background: #fff; }
"""

PAGE = Template(
    """<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>$title</title>
<meta name="viewport" content="width=device-width, initial-scale=1">
<link rel="icon" href="data:,">
<style>$style</style></head>
<body><header>$logout<a href="/">undistort</a> <span class="muted">camera calibration service</span>
</header><main>$body</main>
<script>$script</script></body></html>
"""
)

CAMERAS = Template(
    """<h1>Cameras</h1>
<table id="cameras"><thead><tr><th>camera</th><th>description</th><th>active version</th>
<th>model</th><th>RMS (px)</th><th>versions</th></tr></thead><tbody>$rows</tbody></table>
$empty
<h2>New camera</h2>
<form class="card" id="new-camera">
<label>id <input type="text" name="id" required maxlength="64" placeholder="line3-cam1">
</label>
<label>description <input type="text" name="description" size="36"></label>
<button type="submit">Create</button> <span id="new-camera-status"></span>
</form>
"""
)

CAMERA = Template(
    """<h1>Camera $camera</h1>
<p class="muted">$description</p>
<h2>Profile versions</h2>
$versions
$changes
<h2>Drift checks</h2>
$checks
<h2>Calibrate</h2>
<form class="card" id="upload" data-camera="$camera">
<label>images <input type="file" name="images" accept="image/*" multiple required></label><br>
<label>target <select name="target">$targets</select></label>
<label>pattern <input type="text" name="pattern" value="9x6" size="6" required
  title="COLSxROWS as OpenCV takes it: inner corners of a chessboard, squares of a ChArUco board, circles of a grid"></label>
<label>square size <input type="number" name="square_size" value="1" step="any" min="0"
  required title="square side, or circle spacing of a grid"></label>
<span id="charuco-fields" hidden>
<label>marker size <input type="number" name="marker_size" step="any" min="0"></label>
<label>dictionary <select name="dictionary">$dictionaries</select></label>
<label><input type="checkbox" name="legacy" value="true"> drawn by OpenCV before 4.6</label>
</span>
<label>model <select name="model">$models</select></label>
<label>segments <input type="number" name="segments" value="2" min="1" max="16"></label>
<br><button type="submit">Upload and calibrate</button>
<div id="job" hidden><progress id="job-progress" max="1" value="0"></progress>
<span id="job-status"></span> <span id="job-stage" class="muted"></span>
<ul id="job-images"></ul></div>
</form>
$report
"""
)

#: In the header of every page when the service has tokens: end the login.
LOGOUT_FORM = (
    '<form method="post" action="/logout" class="logout"><button type="submit">log out'
    "</button></form>"
)

LOGIN = Template(
    """<h1>Log in</h1>
$message
<form class="card" method="post" action="/login" id="login">
<input type="hidden" name="next" value="$next">
<label>token <input type="password" name="token" required autocomplete="current-password"
  placeholder="a read, write or admin token"></label>
<button type="submit">Log in</button>
</form>
<p class="muted">The token is kept in an HttpOnly cookie of this site for 12 hours; its role
(read, write or admin) decides what the pages may do.</p>
"""
)

#: The pages' behaviour: create a camera, activate a version, upload images and poll the job.
SCRIPT = """
"use strict";
function authHeaders() {
  // the login cookie authenticates; its CSRF twin proves the call comes from these pages
  const csrf = document.cookie.split("; ").find((c) => c.startsWith("undistort_csrf="));
  return csrf ? {"X-CSRF-Token": csrf.slice("undistort_csrf=".length)} : {};
}
async function errorText(response) {
  try { const body = await response.json(); return body.detail || response.statusText; }
  catch (e) { return response.status + " " + response.statusText; }
}
const newCamera = document.getElementById("new-camera");
if (newCamera) {
  newCamera.addEventListener("submit", async (event) => {
    event.preventDefault();
    const status = document.getElementById("new-camera-status");
    const data = new FormData(newCamera);
    const response = await fetch("/cameras", {
      method: "POST",
      headers: {"Content-Type": "application/json", ...authHeaders()},
      body: JSON.stringify({id: data.get("id"), description: data.get("description") || ""}),
    });
    if (response.ok) { location.href = "/ui/cameras/" + encodeURIComponent(data.get("id")); }
    else { status.className = "error"; status.textContent = await errorText(response); }
  });
}
for (const button of document.querySelectorAll("button[data-activate]")) {
  button.addEventListener("click", async () => {
    const response = await fetch(button.dataset.url, {
      method: "POST",
      headers: {"Content-Type": "application/json", ...authHeaders()},
      body: JSON.stringify({version: Number(button.dataset.activate)}),
    });
    if (response.ok) { location.reload(); }
    else { button.insertAdjacentText("afterend", " " + await errorText(response)); }
  });
}
const upload = document.getElementById("upload");
if (upload) {
  const targetField = upload.querySelector("[name=target]");
  const charucoFields = document.getElementById("charuco-fields");
  const showCharuco = () => { charucoFields.hidden = targetField.value !== "charuco"; };
  targetField.addEventListener("change", showCharuco);
  showCharuco();
  upload.addEventListener("submit", async (event) => {
    event.preventDefault();
    const camera = upload.dataset.camera;
    const data = new FormData(upload);
    if (data.get("target") !== "charuco") {
      data.delete("marker_size"); data.delete("dictionary"); data.delete("legacy");
    }
    document.getElementById("job").hidden = false;
    const status = document.getElementById("job-status");
    status.className = ""; status.textContent = "uploading";
    const response = await fetch("/cameras/" + encodeURIComponent(camera) + "/calibrations", {
      method: "POST", headers: authHeaders(), body: data,
    });
    if (!response.ok) {
      status.className = "failed"; status.textContent = "failed: " + await errorText(response);
      return;
    }
    const accepted = await response.json();
    poll(accepted.calibration_id);
  });
}
async function poll(cid) {
  const status = document.getElementById("job-status");
  const response = await fetch("/calibrations/" + cid, {headers: authHeaders()});
  if (!response.ok) {
    status.className = "failed"; status.textContent = await errorText(response); return;
  }
  const job = await response.json();
  document.getElementById("job-progress").value = job.progress.fraction;
  document.getElementById("job-stage").textContent = job.progress.stage +
    (job.progress.images_total ? " (" + job.progress.images_done + " of " +
     job.progress.images_total + " images)" : "");
  const list = document.getElementById("job-images");
  list.replaceChildren(...job.detections.filter((d) => d.detected !== null).map((d) => {
    const item = document.createElement("li");
    item.textContent = d.name + ": " + (d.detected ? d.corners + " points" : d.reason);
    return item;
  }));
  status.className = job.status;
  if (job.status === "succeeded") {
    status.textContent = "succeeded: profile version " + job.profile_version;
    const link = document.createElement("a");
    link.href = location.pathname; link.textContent = " show it"; link.id = "job-done";
    status.append(link);
  } else if (job.status !== "queued" && job.status !== "running") {
    status.textContent = job.status + ": " + job.error;  // failed, cancelled
  } else {
    status.textContent = job.status;
    setTimeout(() => poll(cid), 500);
  }
}
"""
