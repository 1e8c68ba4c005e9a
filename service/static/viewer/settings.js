// The viewer's camera and constraint settings: the fields of a plan request's "camera",
// "constraints" and "roll", started from the server's defaults (/viewer/defaults.json: what
// a request without them gets), checked as they are typed (a message beside each field),
// and read into the request. A camera left as it was is sent as null, so the server's own
// default (the Javelin with the default cell's gripper as its body) is used exactly.

const $ = (sel) => document.querySelector(sel);

// Camera fields: input id, key of the request's camera, how the field shows the value.
// scale: request value = field value * scale (pixel sizes are typed in µm, sent in mm).
const CAMERA_FIELDS = [
  { id: "cam-width", key: "width", int: true, min: 1, max: 2048, what: "Image width (px)" },
  { id: "cam-height", key: "height", int: true, min: 1, max: 2048, what: "Image height (px)" },
  { id: "cam-focal", key: "focal_length_mm", positive: true, max: 1e4, what: "Focal length (mm)" },
  { id: "cam-pixel-x", key: "pixel_size_mm", index: 0, scale: 1e-3, positive: true, max: 1e4,
    what: "Pixel width (µm)" },
  { id: "cam-pixel-y", key: "pixel_size_mm", index: 1, scale: 1e-3, positive: true, max: 1e4,
    what: "Pixel height (µm)" },
  { id: "cam-fnum", key: "f_number", positive: true, max: 1e3, what: "f-number" },
  { id: "cam-focus", key: "focus_distance_mm", positive: true, max: 1e7, what: "Focus distance (mm)" },
  { id: "cam-coc", key: "coc_mm", positive: true, max: 10, what: "Circle of confusion (mm)" },
];

// Constraints: the checkbox that turns one on and the input of its value (if any).
const CONSTRAINTS = [
  { on: "con-fov", id: "con-fov-margin", key: "fov_margin_px", min: 0, max: 1e6, start: 10,
    what: "The image margin (px)" },
  { on: "con-res", id: "con-res-min", key: "min_px_per_unit", min: 0, max: 1e6, start: 2,
    what: "The resolution (px per part unit)" },
  { on: "con-dof", key: "depth_of_field" },
  { on: "con-angle", id: "con-angle-max", key: "max_angle_deg", min: 0, max: 90, start: 60,
    what: "The largest viewing angle (°)" },
];

const ROLL_LIMIT_DEG = 400;  // the request takes |roll| <= 7 rad (401°)

const fmt = (v) => String(Number(Number(v).toPrecision(6)));

function fieldValue(spec, camera) {
  const v = camera[spec.key];
  const x = spec.index === undefined ? v : (Array.isArray(v) ? v[spec.index] : v);
  return x / (spec.scale || 1);
}

// A number typed in an input, checked: { value } or { error } (a sentence naming the field).
function readNumber(input, spec) {
  const text = input.value.trim();
  const name = spec.what;
  if (text === "") return { error: `${name} is empty: give a number.` };
  const v = Number(text);
  if (!Number.isFinite(v)) return { error: `${name} must be a number, not “${text}”.` };
  if (spec.int && !Number.isInteger(v)) return { error: `${name} must be a whole number.` };
  if (spec.positive && !(v > 0)) return { error: `${name} must be more than 0.` };
  if (spec.min !== undefined && v < spec.min) return { error: `${name} must be at least ${spec.min}.` };
  if (spec.max !== undefined && v > spec.max) return { error: `${name} must be at most ${spec.max}.` };
  return { value: v };
}

function showError(input, error) {
  const out = document.getElementById(`${input.id}-error`);
  input.setAttribute("aria-invalid", error ? "true" : "false");
  if (out) out.textContent = error || "";
}

export class PlanSettings {
  constructor(onChange) {
    this.onChange = onChange;
    this.defaults = null;
    for (const e of document.querySelectorAll("#settings input")) {
      e.addEventListener("input", () => this.changed());
      e.addEventListener("change", () => this.changed());
    }
    $("#settings-reset").addEventListener("click", () => this.reset());
  }

  // The server's defaults: fill the fields with them.
  async load(api) {
    this.defaults = await api.json("/viewer/defaults.json");
    this.reset();
  }

  reset() {
    if (!this.defaults) return;
    this.baseCamera = this.defaults.camera;
    this.fill(this.defaults.camera, this.defaults.constraints, this.defaults.roll);
  }

  // Show a stored request's settings (a deep link): its camera (else the default one), its
  // constraints and roll.
  fill(camera, constraints, roll) {
    // a camera given as a matrix (through the API) has no sensor fields to edit
    const sensor = !camera || (camera.focal_length_mm && camera.pixel_size_mm);
    const cam = camera && sensor ? camera : this.defaults.camera;
    $("#camera-note").textContent = sensor ? "" : "This plan's camera was given as a camera " +
      "matrix, which these fields cannot show: they show the default camera.";
    this.shown = {};
    for (const f of CAMERA_FIELDS) {
      const input = $(`#${f.id}`);
      let v = fieldValue(f, cam);
      if (!Number.isFinite(v)) v = fieldValue(f, this.defaults.camera);  // not in the request
      input.value = Number.isFinite(v) ? fmt(v) : "";
      this.shown[f.id] = input.value;
    }
    this.baseCamera = cam;
    $("#cam-body").checked = !camera || !sensor || !!camera.body;
    const c = constraints || {};
    for (const k of CONSTRAINTS) {
      const on = k.id ? c[k.key] !== null && c[k.key] !== undefined : !!c[k.key];
      $(`#${k.on}`).checked = on;
      if (k.id) $(`#${k.id}`).value = fmt(on ? c[k.key] : k.start);
    }
    $("#cam-roll").value = fmt((roll || 0) * 180 / Math.PI);
    this.changed();
  }

  setDisabled(off) {
    this.disabled = off;
    this.changed();
  }

  // Re-check every field, show the messages and the derived field of view; tell the page.
  changed() {
    const r = this.read();
    this.lastRead = r;
    for (const e of document.querySelectorAll("#settings input")) e.disabled = this.disabled || !this.defaults;
    for (const k of CONSTRAINTS) if (k.id) $(`#${k.id}`).disabled ||= !$(`#${k.on}`).checked;
    $("#settings-reset").disabled = this.disabled || !this.defaults;
    $("#cam-derived").textContent = r.derived || "";
    if (this.onChange) this.onChange(r);
  }

  // { camera, constraints, roll, errors: [sentences] } for the plan request.
  read() {
    if (!this.defaults) return { camera: null, constraints: null, roll: null, errors: [] };
    const errors = [];
    const cam = JSON.parse(JSON.stringify(this.baseCamera));
    let edited = this.baseCamera !== this.defaults.camera;
    const values = {};
    for (const f of CAMERA_FIELDS) {
      const input = $(`#${f.id}`);
      const r = readNumber(input, f);
      showError(input, r.error);
      if (r.error) { errors.push(r.error); continue; }
      values[f.id] = r.value;
      if (input.value === this.shown[f.id]) continue;  // unchanged: the exact value stays
      edited = true;
      const v = r.value * (f.scale || 1);
      if (f.index === undefined) cam[f.key] = v;
      else {
        const pair = Array.isArray(cam[f.key]) ? [...cam[f.key]] : [cam[f.key], cam[f.key]];
        pair[f.index] = v;
        cam[f.key] = pair;
      }
    }
    const changed = CAMERA_FIELDS.some((f) => $(`#${f.id}`).value !== this.shown[f.id]);
    if (changed && cam.name && !cam.name.endsWith(" (edited)")) cam.name = `${cam.name} (edited)`.slice(-128);
    if (!$("#cam-body").checked) { edited = true; delete cam.body; }
    else if (!cam.body) cam.body = this.defaults.camera.body;
    let derived = "";
    if (!errors.length) {
      const px = Array.isArray(cam.pixel_size_mm) ? cam.pixel_size_mm : [cam.pixel_size_mm, cam.pixel_size_mm];
      if (cam.focal_length_mm && px[0] && px[1]) {
        const fov = (n, p) => 2 * Math.atan(n * p / (2 * cam.focal_length_mm)) * 180 / Math.PI;
        derived = `Field of view ${fov(cam.width, px[0]).toFixed(1)}° × ${fov(cam.height, px[1]).toFixed(1)}°; ` +
          `focal length ${fmt(cam.focal_length_mm / px[0])} × ${fmt(cam.focal_length_mm / px[1])} px.`;
      }
    }
    const constraints = {};
    let anyOn = false;
    for (const k of CONSTRAINTS) {
      const on = $(`#${k.on}`).checked;
      if (!k.id) { constraints[k.key] = on; anyOn ||= on; continue; }
      const input = $(`#${k.id}`);
      if (!on) { showError(input, null); constraints[k.key] = null; continue; }
      const r = readNumber(input, k);
      showError(input, r.error);
      if (r.error) { errors.push(r.error); continue; }
      constraints[k.key] = r.value;
      anyOn = true;
    }
    const rollInput = $("#cam-roll");
    const rr = readNumber(rollInput, { min: -ROLL_LIMIT_DEG, max: ROLL_LIMIT_DEG,
      what: "The camera roll (°)" });
    showError(rollInput, rr.error);
    if (rr.error) errors.push(rr.error);
    return {
      camera: edited ? cam : null,
      constraints: anyOn ? constraints : null,
      roll: rr.error || rr.value === 0 ? null : rr.value * Math.PI / 180,
      errors, derived, values,
    };
  }
}
