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
// Activate a version (delegated: the versions table is redrawn after a job). A version the
// quality gate rejected is activated only after the operator confirms it (force).
document.addEventListener("click", async (event) => {
  const button = event.target.closest("button[data-activate]");
  if (!button) { return; }
  const force = button.dataset.force === "true";
  if (force && !confirm("The quality gate rejected version " + button.dataset.activate +
                        ". Serve it to the line anyway?")) { return; }
  const response = await fetch(button.dataset.url, {
    method: "POST",
    headers: {"Content-Type": "application/json", ...authHeaders()},
    body: JSON.stringify({version: Number(button.dataset.activate), force: force}),
  });
  if (response.ok) { location.reload(); }
  else { button.insertAdjacentText("afterend", " " + await errorText(response)); }
});
// Redraw the versions, changes and calibrations of this page from the server (after a job).
async function refreshVersions() {
  const response = await fetch(location.pathname, {headers: authHeaders()});
  if (!response.ok) { return; }
  const page = new DOMParser().parseFromString(await response.text(), "text/html");
  const fresh = page.getElementById("versions-part");
  const part = document.getElementById("versions-part");
  if (fresh && part) { part.replaceWith(fresh); }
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
// The quality gate's verdict of a finished job: its status and every reason, in colour.
function showVerdict(verdict) {
  const line = document.getElementById("job-verdict");
  const reasons = document.getElementById("job-reasons");
  if (!verdict) { line.hidden = true; reasons.replaceChildren(); return; }
  line.hidden = false;
  const status = document.getElementById("job-verdict-status");
  status.textContent = verdict.status;
  line.className = "verdict-" + verdict.status;
  reasons.replaceChildren(...verdict.reasons.map((r) => {
    const item = document.createElement("li");
    item.className = "verdict-" + r.level;
    item.textContent = r.level + ": " + r.message;
    return item;
  }));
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
  showVerdict(job.verdict);
  status.className = job.status;
  if (job.status === "succeeded") {
    status.textContent = "succeeded: profile version " + job.profile_version + " is active";
    const link = document.createElement("a");
    link.href = location.pathname; link.textContent = " show it"; link.id = "job-done";
    status.append(link);
    status.dataset.done = "true";
    refreshVersions();
  } else if (job.status === "rejected") {
    // the reasons are listed once, below, by showVerdict
    status.textContent = "rejected by the quality gate: profile version " + job.profile_version +
      " is stored for inspection, not activated";
    status.dataset.done = "true";
    refreshVersions();
  } else if (job.status !== "queued" && job.status !== "running") {
    status.textContent = job.status + ": " + job.error;  // failed, cancelled
    status.dataset.done = "true";
    refreshVersions();  // the calibrations table keeps it after a reload
  } else {
    status.textContent = job.status;
    setTimeout(() => poll(cid), 500);
  }
}
