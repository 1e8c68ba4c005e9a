// The visplan viewer page: upload a part, pick the target face, edit the workspace, plan
// with progress from the event stream, look at the regions and viewpoints, download the
// results. document.body.dataset.state is "loading" while anything is under way, "ready"
// when idle, "error" after a failure (the message is in #status). window.visplanViewer
// exposes read-only state for tests and users' own tools.
import { Api, ApiError } from "./api.js";
import { SceneView } from "./scene.js";
import { PlanSettings } from "./settings.js";

const $ = (sel) => document.querySelector(sel);
const root = document.body.dataset.root || "";
const api = new Api(root);
const view = new SceneView($("#view"));
const settings = new PlanSettings(() => updateButtons());

const state = {
  part: null, occluders: [], faces: new Map(), targetFace: null, hoverFace: null,
  plan: null, events: [], result: null, robot: null, robotError: null,
  selectedViewpoint: null, imageLoaded: null, abort: null,
};
let busy = 0;
let failed = false;

// ------------------------------------------------------------------------ page state
function setStatus(text, isError = false) {
  const s = $("#status");
  s.textContent = text;
  s.classList.toggle("error", isError);
  s.setAttribute("role", isError ? "alert" : "status");
}

function updateState() {
  document.body.dataset.state = failed ? "error" : busy > 0 ? "loading" : "ready";
}

// Run an async step with the page in "loading"; a failure puts it in "error".
async function step(label, fn) {
  busy++;
  failed = false;
  updateState();
  if (label) setStatus(label);
  try {
    return await fn();
  } catch (e) {
    if (e && e.name === "AbortError") return undefined;  // a newer step replaced this one
    if (e instanceof ApiError && e.status === 401) askKey("The key was refused (401).");
    failed = true;
    setStatus(e.message || String(e), true);
    return undefined;
  } finally {
    busy--;
    updateState();
  }
}

function unitName() { return state.part?.units || "mm"; }
function unitLabel() { return state.part?.units ? state.part.units : "mm (assumed)"; }
const fmt = (v, digits = 4) => Number(v).toPrecision(digits).replace(/\.?0+(e|$)/, "$1");
const fmtVec = (v) => `(${v.map((x) => fmt(x)).join(", ")})`;

function fillDl(dl, rows) {
  dl.replaceChildren();
  for (const [k, v] of rows) {
    const dt = document.createElement("dt"); dt.textContent = k;
    const dd = document.createElement("dd"); dd.textContent = v;
    dl.append(dt, dd);
  }
}

// ------------------------------------------------------------------------- API key
function askKey(message) {
  $("#key-section").hidden = false;
  $("#key-error").textContent = message || "";
  $("#key-input").focus();
}

$("#key-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  api.setKey($("#key-input").value.trim());
  $("#key-input").value = "";
  const ok = await step("Checking the key…", async () => {
    if (await api.needsKey()) throw new ApiError(401, "The server refused this key.");
    return true;
  });
  if (ok) {
    $("#key-section").hidden = true;
    $("#key-forget-row").hidden = false;
    setStatus("Key accepted.");
    start();
  } else {
    api.setKey(null);
  }
});

$("#key-forget").addEventListener("click", () => {
  api.setKey(null);
  $("#key-forget-row").hidden = true;
  askKey("Key forgotten.");
});

// ---------------------------------------------------------------------------- upload
const drop = $("#drop");
const fileInput = $("#file");
drop.addEventListener("click", () => fileInput.click());
drop.addEventListener("keydown", (ev) => {
  if (ev.key === "Enter" || ev.key === " ") { ev.preventDefault(); fileInput.click(); }
});
drop.addEventListener("dragover", (ev) => { ev.preventDefault(); drop.classList.add("over"); });
drop.addEventListener("dragleave", () => drop.classList.remove("over"));
drop.addEventListener("drop", (ev) => {
  ev.preventDefault();
  drop.classList.remove("over");
  const file = ev.dataTransfer?.files?.[0];
  if (file) uploadFile(file);
});
fileInput.addEventListener("change", () => {
  const file = fileInput.files[0];
  if (file) uploadFile(file);
  fileInput.value = "";
});

async function uploadFile(file) {
  await step(`Uploading ${file.name}…`, async () => {
    const part = await api.uploadPart(file, $("#units").value);
    await showPart(part);
    history.pushState(null, "", `${root}/viewer/`);
    setStatus(`Part ${part.id} loaded: hover a face, click to make it the target.`);
  });
}

async function showPart(part) {
  state.part = part;
  resetPlan();
  state.occluders = [];
  view.clearOccluders();
  renderOccluders();
  const [glb, faces] = await Promise.all([api.arrayBuffer(`/v1/parts/${part.id}/mesh.glb`),
    api.allFaces(part.id)]);
  state.faces = new Map(faces.map((f) => [f.id, f]));
  await view.loadPart(glb);
  const u = unitLabel();
  fillDl($("#part-info"), [
    ["id", part.id], ["file", `${part.filename || "?"} (${part.format})`],
    ["units", u],
    ["size", `${fmtVec(part.bounds.min)} – ${fmtVec(part.bounds.max)} ${unitName()}`],
    ["triangles", String(part.triangle_count)], ["planar faces", String(part.face_count)],
    ["watertight", part.watertight ? "yes" : "no"]]);
  document.querySelectorAll("[data-unit]").forEach((e) => { e.textContent = `(${unitName()})`; });
  document.querySelectorAll("[data-unit3]").forEach((e) => { e.textContent = `(${unitName()}³)`; });
  document.querySelectorAll("[data-unit-name]").forEach((e) => { e.textContent = unitName(); });
  $("#face-id").disabled = false;
  $("#face-id").max = String(part.face_count - 1);
  document.querySelectorAll("[data-view], #ws-fit, #workspace input, #add-occluder").forEach((e) => {
    e.disabled = false;
  });
  setWorkspace(part.default_workspace);
  selectFace(null);
}

// ------------------------------------------------------------------------- occluders
$("#add-occluder").addEventListener("click", () => $("#occluder-file").click());
$("#occluder-file").addEventListener("change", () => {
  const file = $("#occluder-file").files[0];
  $("#occluder-file").value = "";
  if (!file) return;
  step(`Uploading the occluder ${file.name}…`, async () => {
    const occ = await api.uploadPart(file, $("#units").value);
    if (occ.id === state.part.id) throw new Error("That file is the part itself.");
    await addOccluder(occ);
    setStatus(`Occluder ${occ.id} added; it takes part in the next plan.`);
  });
});

async function addOccluder(occ) {
  await view.addOccluder(occ.id, await api.arrayBuffer(`/v1/parts/${occ.id}/mesh.glb`));
  state.occluders = state.occluders.filter((o) => o.id !== occ.id).concat([occ]);
  renderOccluders();
}

function renderOccluders() {
  const list = $("#occluders");
  list.replaceChildren();
  for (const occ of state.occluders) {
    const li = document.createElement("li");
    li.textContent = `${occ.filename || occ.id} (${occ.triangle_count} triangles) `;
    const b = document.createElement("button");
    b.type = "button";
    b.textContent = "Remove";
    b.setAttribute("aria-label", `Remove occluder ${occ.filename || occ.id}`);
    b.dataset.occluder = occ.id;
    b.addEventListener("click", () => {
      state.occluders = state.occluders.filter((o) => o.id !== occ.id);
      view.removeOccluder(occ.id);
      renderOccluders();
    });
    li.append(b);
    list.append(li);
  }
}

// ----------------------------------------------------------------------- target face
function selectFace(id) {
  state.targetFace = id;
  view.setOverlay("target", id);
  const face = id === null ? null : state.faces.get(id);
  if (face) {
    $("#face-id").value = String(id);
    fillDl($("#face-info"), [["face", String(face.id)],
      ["area", `${fmt(face.area)} ${unitName()}²`], ["normal", fmtVec(face.normal)],
      ["centroid", `${fmtVec(face.centroid)} ${unitName()}`],
      ["boundary loops", String(face.loop_count)]]);
  } else {
    $("#face-info").replaceChildren();
  }
  updateButtons();
}

const canvas = view.renderer.domElement;
let downAt = null;
canvas.addEventListener("pointerdown", (ev) => { downAt = [ev.clientX, ev.clientY]; });
canvas.addEventListener("pointermove", (ev) => {
  if (ev.buttons) return;  // orbiting
  const id = view.faceAt(ev.clientX, ev.clientY);
  if (id !== state.hoverFace) {
    state.hoverFace = id;
    view.setOverlay("hover", id);
    canvas.title = id === null ? "" : `face ${id}`;
  }
});
canvas.addEventListener("pointerleave", () => { state.hoverFace = null; view.setOverlay("hover", null); });
canvas.addEventListener("pointerup", (ev) => {
  if (!downAt || Math.hypot(ev.clientX - downAt[0], ev.clientY - downAt[1]) > 4) return;
  downAt = null;
  const vp = view.viewpointAt(ev.clientX, ev.clientY);
  if (vp) { selectViewpoint(vp); return; }
  if (planActive()) return;  // the target of a running plan stays
  const id = view.faceAt(ev.clientX, ev.clientY);
  if (id !== null) selectFace(id);
});
$("#face-id").addEventListener("change", () => {
  const id = Number($("#face-id").value);
  if (Number.isInteger(id) && state.faces.has(id)) selectFace(id);
  else setStatus(`There is no face ${$("#face-id").value}: the part has faces 0..${state.part.face_count - 1}.`, true);
});
document.querySelectorAll("[data-view]").forEach((b) => b.addEventListener("click", () => {
  const dirs = { top: [0, 0, -1], front: [0, 1, 0], side: [-1, 0, 0], iso: [-1, -0.9, -0.8] };
  view.viewAlong(dirs[b.dataset.view]);
}));

// ------------------------------------------------------------------------ workspace
function wsInputs(which) { return [0, 1, 2].map((i) => $(`#ws-${which}-${i}`)); }

function setWorkspace(box) {
  wsInputs("min").forEach((e, i) => { e.value = fmt(box.min[i], 6); });
  wsInputs("max").forEach((e, i) => { e.value = fmt(box.max[i], 6); });
  workspaceChanged();
}

function readWorkspace() {
  const min = wsInputs("min").map((e) => Number(e.value));
  const max = wsInputs("max").map((e) => Number(e.value));
  if ([...min, ...max].some((v, i) => !Number.isFinite(v) || [...wsInputs("min"), ...wsInputs("max")][i].value === "")) {
    return { error: "Every workspace bound must be a number." };
  }
  const bad = [0, 1, 2].filter((i) => !(min[i] < max[i])).map((i) => "xyz"[i]);
  if (bad.length) return { error: `Workspace min must be below max (${bad.join(", ")}).` };
  return { min, max };
}

function workspaceChanged() {
  const ws = readWorkspace();
  $("#ws-error").textContent = ws.error || "";
  view.setWorkspace(ws.min, ws.max);
  updateButtons();
}
[...wsInputs("min"), ...wsInputs("max")].forEach((e) => e.addEventListener("input", workspaceChanged));
$("#ws-fit").addEventListener("click", () => { if (state.part) setWorkspace(state.part.default_workspace); });

// ----------------------------------------------------------------------------- plan
const ACTIVE = new Set(["queued", "running"]);
function planActive() { return state.plan && ACTIVE.has(state.plan.status); }

function updateButtons() {
  const ws = readWorkspace();
  const errors = $("#want-viewpoints").checked ? settings.read().errors : [];
  $("#settings-error").textContent = errors.length
    ? `Fix ${errors.length === 1 ? "this setting" : `these ${errors.length} settings`} to plan: ${errors.join(" ")}` : "";
  $("#submit").disabled = !state.part || state.targetFace === null || !!ws.error || planActive() ||
    errors.length > 0;
  $("#cancel").disabled = !planActive();
}

function resetPlan() {
  if (state.abort) state.abort.abort();
  state.plan = null; state.events = []; state.result = null; state.robot = null;
  state.robotError = null; state.selectedViewpoint = null; state.imageLoaded = null;
  view.clearResult();
  $("#result-section").hidden = true;
  $("#progress").value = 0;
  $("#plan-status").textContent = "";
  updateButtons();
}

function showProgress(ev) {
  state.plan = { ...(state.plan || {}), id: ev.id, status: ev.status,
    fraction: ev.progress.fraction, stage: ev.progress.stage };
  state.events.push(ev);
  $("#progress").value = ev.progress.fraction;
  $("#progress").textContent = `${Math.round(ev.progress.fraction * 100)} %`;
  let text = `${ev.status} · ${Math.round(ev.progress.fraction * 100)} % · ${ev.progress.stage}`;
  if (ev.attempts > 1) text += ` · attempt ${ev.attempts}`;
  if (ev.error) text += ` · ${ev.error.kind}: ${ev.error.message}`;
  $("#plan-status").textContent = text;
  updateButtons();
}

$("#submit").addEventListener("click", () => {
  const ws = readWorkspace();
  if (ws.error || state.targetFace === null) return;
  const body = { part_id: state.part.id, target: { face_id: state.targetFace },
    workspace: { min: ws.min, max: ws.max }, viewpoints: $("#want-viewpoints").checked,
    occluder_part_ids: state.occluders.map((o) => o.id) };
  if (body.viewpoints) {
    const s = settings.read();
    if (s.errors.length) return;
    for (const key of ["camera", "constraints", "roll"]) if (s[key] !== null) body[key] = s[key];
  }
  resetPlan();
  state.planRequest = body;
  step("Submitting the plan…", async () => {
    const plan = await api.post("/v1/plans", body,
      { "Idempotency-Key": crypto.randomUUID ? crypto.randomUUID() : String(Math.random()) });
    history.pushState(null, "", `${root}/viewer/plans/${plan.id}`);
    state.plan = { id: plan.id, status: plan.status, fraction: plan.progress.fraction,
      stage: plan.progress.stage };
    await followAndShow(plan.id);
  });
});

$("#cancel").addEventListener("click", () => {
  if (!planActive()) return;
  step("Canceling…", async () => {
    await api.post(`/v1/plans/${state.plan.id}/cancel`, {});
  });
});

async function followAndShow(planId) {
  setStatus(`Plan ${planId}: following its progress…`);
  state.abort = new AbortController();
  const final = await api.followPlan(planId, showProgress, state.abort.signal);
  updateButtons();
  if (final.status === "succeeded") {
    await showResult(planId);
  } else if (final.status === "failed") {
    throw new Error(`Plan ${planId} failed: ${final.error ? `${final.error.kind}: ${final.error.message}` : "no reason given"}`);
  } else {
    setStatus(`Plan ${planId} was canceled.`);
  }
}

// --------------------------------------------------------------------------- results
async function showResult(planId) {
  setStatus(`Plan ${planId}: loading the result…`);
  const [result, glb] = await Promise.all([api.json(`/v1/plans/${planId}/result`),
    api.arrayBuffer(`/v1/plans/${planId}/regions.glb`)]);
  state.result = result;
  const vps = result.viewpoints || [];
  const drawn = new Set((state.planRequest?.occluder_part_ids || []).map((id, k) =>
    (state.occluders.some((o) => o.id === id) ? k : -1)).filter((k) => k >= 0));
  await view.loadResult(glb, vps.map((v) => v.id), drawn);
  const u = result.units || unitName();
  const vis = result.visible_region, occ = result.occluded_region;
  fillDl($("#volumes"), [["viewing volume", `${fmt(vis.volume)} ${u}³`],
    ["occluded volume", `${fmt(occ.volume)} ${u}³`],
    ["components", String(vis.components.length)],
    ...(result.camera ? [["camera", `${result.camera.name || "custom"}, ${result.camera.width} × ${result.camera.height} px` +
      (result.camera.focal_length_mm ? `, ${fmt(result.camera.focal_length_mm)} mm lens` : "")]] : []),
    ...(result.warnings.length ? [["warnings", result.warnings.join("; ")]] : [])]);
  const tbody = $("#components tbody");
  tbody.replaceChildren();
  for (const c of vis.components) {
    const tr = document.createElement("tr");
    for (const text of [String(c.index), fmt(c.volume),
      vis.volume > 0 ? `${(100 * c.volume / vis.volume).toFixed(1)} %` : "–"]) {
      const td = document.createElement("td"); td.textContent = text; tr.append(td);
    }
    tbody.append(tr);
  }
  const list = $("#viewpoints");
  list.replaceChildren();
  for (const v of vps) {
    const li = document.createElement("li");
    const b = document.createElement("button");
    b.type = "button";
    b.dataset.viewpoint = v.id;
    b.textContent = `${v.id} — clearance ${fmt(v.clearance)} ${u}`;
    b.addEventListener("click", () => selectViewpoint(v.id));
    li.append(b);
    list.append(li);
  }
  $("#viewpoint-note").textContent = result.viewpoints === null || result.viewpoints === undefined
    ? "This plan was submitted without viewpoints."
    : `${vps.length} viewpoint(s); click one in the list or its frustum in the view.` +
      (result.viewpoints_infeasible.length ? ` ${result.viewpoints_infeasible.length} infeasible.` : "");
  const infeasible = $("#infeasible");
  infeasible.replaceChildren();
  for (const i of result.viewpoints_infeasible || []) {
    const li = document.createElement("li");
    li.textContent = `No ${i.kind} viewpoint: ${i.message}`;
    infeasible.append(li);
  }
  const base = `${root}/v1/plans/${planId}`;
  $("#dl-glb").href = `${base}/regions.glb`;
  $("#dl-glb").download = `${planId}-regions.glb`;
  $("#dl-json").href = `${base}/result`;
  $("#dl-json").download = `${planId}-result.json`;
  $("#dl-robot").href = `${base}/robot-program?robot=crr`;
  $("#dl-robot").download = `${planId}-robot-program-crr.json`;
  $("#dl-robot").parentElement.hidden = !vps.length;
  $("#viewpoint-detail").hidden = true;
  for (const [id, on] of [["visible_region", $("#show-visible").checked],
    ["occluded_region", $("#show-occluded").checked], ["viewpoints", $("#show-viewpoints").checked]]) {
    view.setShown(id, on);
  }
  $("#result-section").hidden = false;
  if (vps.length) {
    try {
      state.robot = await api.json(`/v1/plans/${planId}/robot-program?robot=crr&planning_scene=false`);
    } catch (e) {
      state.robotError = e.message;
    }
  }
  setStatus(`Plan ${planId} succeeded: ${vis.components.length} viewing component(s).`);
}

$("#want-viewpoints").addEventListener("change", () => settings.setDisabled(!$("#want-viewpoints").checked));

for (const [box, name] of [["#show-visible", "visible_region"], ["#show-occluded", "occluded_region"],
  ["#show-viewpoints", "viewpoints"], ["#show-workspace", "workspace"], ["#show-path", "camera-path"]]) {
  $(box).addEventListener("change", () => view.setShown(name, $(box).checked));
}
$("#frame-path").addEventListener("click", () => view.framePath());
$("#see-through").addEventListener("change", () => view.setPartSeeThrough($("#see-through").checked));

// Downloads go through fetch so that the API key is sent (a plain link cannot send it).
for (const id of ["#dl-glb", "#dl-json", "#dl-robot"]) {
  $(id).addEventListener("click", async (ev) => {
    if (!api.key) return;  // no key: the link works as it is
    ev.preventDefault();
    const a = ev.currentTarget;
    await step(`Downloading ${a.download}…`, async () => {
      const blob = await api.blob(a.getAttribute("href").slice(root.length));
      const tmp = document.createElement("a");
      tmp.href = URL.createObjectURL(blob);
      tmp.download = a.download;
      document.body.append(tmp);
      tmp.click();
      tmp.remove();
      setTimeout(() => URL.revokeObjectURL(tmp.href), 10000);
      setStatus(`Downloaded ${a.download}.`);
    });
  });
}

function selectViewpoint(id) {
  const vp = (state.result?.viewpoints || []).find((v) => v.id === id);
  if (!vp) return;
  state.selectedViewpoint = id;
  state.imageLoaded = null;
  view.selectViewpoint(id);
  document.querySelectorAll("#viewpoints button").forEach((b) => {
    b.setAttribute("aria-pressed", String(b.dataset.viewpoint === id));
  });
  const u = state.result.units || unitName();
  $("#viewpoint-detail").hidden = false;
  $("#vp-title").textContent = `Viewpoint ${id}`;
  fillDl($("#vp-info"), [["kind", vp.kind], ["component", String(vp.component)],
    ["position", `${fmtVec(vp.position)} ${u}`],
    ["clearance", `${fmt(vp.clearance)} ${u}`],
    ...(vp.distance != null ? [["distance to target", `${fmt(vp.distance)} ${u}`]] : []),
    ["bounded by", vp.bounded_by.join(", ") || "–"]]);
  const reach = state.robot?.views.find((v) => v.id === id);
  if (state.robotError) fillDl($("#vp-robot"), [["robot program", state.robotError]]);
  else if (!reach) fillDl($("#vp-robot"), [["reachable", "not in the robot program"]]);
  else if (reach.reachable) {
    fillDl($("#vp-robot"), [["reachable", `yes (${reach.path || "straight"} path)`],
      ["joints", reach.joints.map((j) => fmt(j)).join(", ") + " (m, rad: x, y, z, yaw, pitch, roll)"],
      ...(reach.clearance != null ? [["robot clearance", `${fmt(reach.clearance * 1000)} mm`]] : [])]);
  } else {
    const e = reach.error || {};
    fillDl($("#vp-robot"), [["reachable", `no: ${e.kind || "?"}`],
      ...(e.joint ? [["failing joint", `${e.joint} = ${fmt(e.value)} outside [${fmt(e.lower)}, ${fmt(e.upper)}]`]] : []),
      ["why", e.message || ""]]);
  }
  const path = $("#vp-path");
  path.replaceChildren();
  for (const w of state.robot?.waypoints || []) {
    if (!w.label.endsWith(`:${id}`)) continue;
    const li = document.createElement("li");
    li.textContent = `${w.label.split(":")[0]} at ${(w.time_from_start.sec + w.time_from_start.nanosec / 1e9).toFixed(2)} s` +
      (w.camera2object ? `, camera at ${fmtVec(w.camera2object.slice(0, 3).map((r) => r[3]))} ${u}` : "");
    path.append(li);
  }
  const segments = cameraPathOf(vp);
  view.setCameraPath(segments);
  $("#path-legend").hidden = !segments;
  $("#frame-path").hidden = !segments;
  $("#vp-path-note").textContent = segments
    ? "Drawn in the 3-D view (toggle: “camera path” under Show)."
    : state.robotError ? "" : "No camera path: the robot program does not visit this viewpoint.";
  const img = $("#vp-image");
  img.alt = `Synthetic camera image from viewpoint ${id}`;
  step(`Rendering the image of ${id}…`, async () => {
    const blob = await api.blob(`/v1/plans/${state.plan.id}/viewpoints/${id}/image.png`);
    if (state.selectedViewpoint !== id) return;
    if (img.src.startsWith("blob:")) URL.revokeObjectURL(img.src);
    img.src = URL.createObjectURL(blob);
    await img.decode();
    state.imageLoaded = { id, width: img.naturalWidth, height: img.naturalHeight };
    setStatus(`Viewpoint ${id}: image ${img.naturalWidth} × ${img.naturalHeight} px.`);
  });
}

// The camera's path for a viewpoint from the robot program's waypoints (their camera poses
// and tracks, part frame and units): the moves from the previous stop to the approach pose
// (a detour's legs included), the approach into the view, the line of sight at the view,
// the retreat. null when the program does not visit the viewpoint.
function cameraPathOf(vp) {
  const wps = state.robot?.waypoints || [];
  const iv = wps.findIndex((w) => w.label === `view:${vp.id}`);
  if (iv < 0 || !wps[iv].camera2object) return null;
  let first = iv;  // the view's own waypoints before it: retreat_up, travel, approach
  while (first > 0 && wps[first - 1].label.endsWith(`:${vp.id}`)) first--;
  // no approach pose (out of reach even at 1 mm): the move into the view is a transit
  const hasApproach = iv > 0 && wps[iv - 1].label === `approach:${vp.id}`;
  const join = (tracks) => tracks.reduce((all, t) => all.concat(all.length ? t.slice(1) : t), []);
  const segments = [];
  const transit = join(wps.slice(first, hasApproach ? iv : iv + 1).map((w) => w.camera_track || []));
  if (transit.length > 1) segments.push({ kind: "transit", points: transit });
  const approach = hasApproach ? wps[iv].camera_track || [] : [];
  if (approach.length > 1) segments.push({ kind: "approach", points: approach });
  const c2o = wps[iv].camera2object;
  const eye = c2o.slice(0, 3).map((r) => r[3]);
  const axis = c2o.slice(0, 3).map((r) => r[2]);
  const face = state.faces.get(state.targetFace);
  const reach = vp.distance ?? (face ? Math.hypot(...face.centroid.map((x, i) => x - eye[i]))
    : approach.length ? 2 * Math.hypot(...approach[0].map((x, i) => x - eye[i])) : 0.1 * Math.hypot(...eye));
  segments.push({ kind: "view", points: [eye, eye.map((x, i) => x + reach * axis[i])] });
  const after = wps[iv + 1];
  if (after && after.label === `retreat:${vp.id}`) segments.push({ kind: "retreat", points: after.camera_track || [] });
  return segments;
}

// ------------------------------------------------------------------------ deep links
async function openPlan(planId) {
  const plan = await api.json(`/v1/plans/${planId}`);
  const part = await api.json(`/v1/parts/${plan.part_id}`).catch((e) => {
    throw new Error(`The part ${plan.part_id} of plan ${planId} is gone (${e.message}).`);
  });
  await showPart(part);
  const req = plan.request;
  state.planRequest = req;
  settings.fill(req.camera, req.constraints, req.roll);
  $("#want-viewpoints").checked = req.viewpoints ?? ["camera", "constraints", "roll"].some((k) => req[k] != null);
  settings.setDisabled(!$("#want-viewpoints").checked);
  if (req.target && req.target.face_id !== undefined && req.target.face_id !== null) selectFace(req.target.face_id);
  if (req.workspace) setWorkspace(req.workspace);
  for (const id of req.occluder_part_ids || []) {
    try {
      await addOccluder(await api.json(`/v1/parts/${id}`));
    } catch (e) {
      if (!(e instanceof ApiError && e.status === 404)) throw e;  // deleted since: the result keeps it
    }
  }
  state.plan = { id: plan.id, status: plan.status, fraction: plan.progress.fraction,
    stage: plan.progress.stage };
  await followAndShow(planId);
}

async function start() {
  await step("Connecting…", async () => {
    if (!settings.defaults) await settings.load(api);
    if (await api.needsKey()) {
      askKey();
      setStatus("This server needs an API key.");
      return;
    }
    if (api.key) $("#key-forget-row").hidden = false;
    const m = location.pathname.match(/\/viewer\/plans\/([^/]+)$/);
    const c = location.pathname.match(/\/viewer\/coverages\/([^/]+)$/);  // issue 17
    if (m) await openPlan(decodeURIComponent(m[1]));
    else if (c) {
      const { openCoverage } = await import("./coverage.js");
      await openCoverage({ api, view, showPart, setStatus }, decodeURIComponent(c[1]));
    } else setStatus("Drop a mesh file (or choose one) to start.");
  });
}

// Back / forward between /viewer/ and /viewer/plans/{id}: open what the address names.
window.addEventListener("popstate", () => location.reload());

window.visplanViewer = Object.freeze({
  sceneNames: () => view.sceneNames(),
  isShown: (name) => view.isShown(name),
  partOpacity: () => view.partOpacity(),
  part: () => state.part && { ...state.part },
  occluders: () => state.occluders.map((o) => o.id),
  targetFace: () => state.targetFace,
  hoverFace: () => state.hoverFace,
  plan: () => state.plan && { ...state.plan },
  events: () => state.events.map((e) => ({ ...e })),
  result: () => state.result && JSON.parse(JSON.stringify(state.result)),
  robot: () => state.robot && JSON.parse(JSON.stringify(state.robot)),
  selectedViewpoint: () => state.selectedViewpoint,
  imageLoaded: () => state.imageLoaded && { ...state.imageLoaded },
  project: (partPoint) => view.project(partPoint),
  viewpointPixel: (id) => view.viewpointPixel(id),
  workspace: () => readWorkspace(),
  settings: () => JSON.parse(JSON.stringify(settings.read())),
  planRequest: () => state.planRequest && JSON.parse(JSON.stringify(state.planRequest)),
  cameraPath: () => view.cameraPathPoints(),
  cameraPathStyle: () => view.cameraPathStyle(),
  viewCamera: () => view.camera.position.toArray(),
});

start();
