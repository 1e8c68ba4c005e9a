// A coverage in the visplan viewer (issue 17): /viewer/coverages/{id} opens a coverage job,
// follows it to its end, and draws its result over the part: every target in a colour of
// its own, every chosen view as a frustum in the colour of a target it sees, labelled with
// its tour step and the targets it sees, and the robot tour as a line through the views in
// visiting order. A panel section lists the views, the tour and the unseen targets with
// their reasons. Kept apart from main.js and scene.js (which it only calls), so that the
// plan page works without it; window.visplanCoverage exposes read-only state for tests.
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

// Okabe-Ito (told apart with every common colour-vision deficiency), grey left out: the part.
export const TARGET_COLOURS = [0xe69f00, 0x56b4e9, 0x009e73, 0xf0e442, 0x0072b2, 0xd55e00,
  0xcc79a7, 0x000000];
const UNSEEN = 0x7f7f7f;
const TOUR = 0x222222;

const hex = (c) => `#${c.toString(16).padStart(6, "0")}`;
export const targetColour = (i) => TARGET_COLOURS[i % TARGET_COLOURS.length];

function parseGlb(buffer) {
  return new Promise((resolve, reject) => {
    new GLTFLoader().parse(buffer, "", resolve, (e) => reject(new Error(
      `the coverage GLB could not be read: ${e && e.message ? e.message : e}`)));
  });
}

// A text label that always faces the camera, about `height` (glTF units) tall.
function label(text, colour, height) {
  const canvas = document.createElement("canvas");
  const ctx = canvas.getContext("2d");
  const font = "bold 40px sans-serif";
  ctx.font = font;
  canvas.width = Math.ceil(ctx.measureText(text).width) + 48;
  canvas.height = 56;
  ctx.font = font;
  ctx.fillStyle = "rgba(255, 255, 255, 0.9)";
  ctx.fillRect(0, 0, canvas.width, canvas.height);
  ctx.fillStyle = hex(colour);  // the view's colour as a bar, the text dark (yellow reads badly)
  ctx.fillRect(0, 0, 24, canvas.height);
  ctx.fillStyle = "#222222";
  ctx.textBaseline = "middle";
  ctx.fillText(text, 36, canvas.height / 2);
  const texture = new THREE.CanvasTexture(canvas);
  texture.colorSpace = THREE.SRGBColorSpace;  // the canvas is sRGB, as the swatches are
  const sprite = new THREE.Sprite(new THREE.SpriteMaterial({
    map: texture, depthTest: false, transparent: true }));
  sprite.scale.set(height * canvas.width / canvas.height, height, 1);
  sprite.renderOrder = 10;
  return sprite;
}

// The coverage's scene: a group of targets, regions, frusta, labels and the tour line.
// The GLB's nodes carry their glTF matrices; the part is drawn by the page already.
function buildScene(gltf, result, tourOrder) {
  const group = new THREE.Group();
  group.name = "coverage";
  const nodes = [];
  gltf.scene.traverse((o) => { if (o !== gltf.scene && o.parent === gltf.scene) nodes.push(o); });
  const views = result.views;
  const viewColour = (v) => targetColour(v.targets.length ? Math.min(...v.targets) : 0);
  const box = new THREE.Box3();
  for (const n of nodes) if (n.name !== "part") box.expandByObject(n);
  const size = box.isEmpty() ? 0.1 : box.getSize(new THREE.Vector3()).length();
  const frusta = new Map();
  for (const node of nodes) {
    node.removeFromParent();
    // the GLB's own node name (GLTFLoader sanitises names: "view_0:t0+t1" loses its ":")
    const index = gltf.parser.associations.get(node)?.nodes;
    const name = (index !== undefined ? gltf.parser.json.nodes[index].name : node.name) || "";
    const view = name.startsWith("view_") ? views.find((v) => name.startsWith(`${v.id}:`)) : null;
    if (name.startsWith("target_")) {
      const i = Number(name.slice(7));
      const colour = result.unseen.some((u) => u.target === i) ? UNSEEN : targetColour(i);
      node.traverse((o) => {
        if (o.isMesh) o.material = new THREE.MeshBasicMaterial({ color: colour,
          side: THREE.DoubleSide, polygonOffset: true, polygonOffsetFactor: -2,
          polygonOffsetUnits: -2 });
      });
      node.name = `coverage-target-${i}`;
      group.add(node);
    } else if (name.startsWith("region_")) {
      const i = Number(name.slice(7));
      node.traverse((o) => {
        if (!o.isMesh) return;
        o.material = new THREE.MeshStandardMaterial({ color: targetColour(i), transparent: true,
          opacity: 0.2, depthWrite: false, side: THREE.DoubleSide, roughness: 0.9 });
        o.renderOrder = 4;
      });
      node.name = `coverage-region-${i}`;
      node.visible = false;
      group.add(node);
    } else if (view) {
      node.traverse((o) => {
        if (!o.isMesh) return;
        o.material = new THREE.MeshBasicMaterial({ color: viewColour(view), transparent: true,
          opacity: 0.85, side: THREE.DoubleSide });
        o.renderOrder = 5;
      });
      node.name = `coverage-${view.id}`;
      node.userData.targets = [...view.targets];
      frusta.set(view.id, node);
      group.add(node);
    } else {
      node.traverse((o) => { if (o.geometry) o.geometry.dispose(); });
    }
  }
  // labels: tour step (when the view is on the tour), view id and the targets it sees
  for (const v of views) {
    const node = frusta.get(v.id);
    if (!node) continue;
    const step = tourOrder.indexOf(v.id);
    const text = `${step >= 0 ? `${step + 1}. ` : ""}${v.id}: ${v.targets.map((t) => `t${t}`).join(" ")}`;
    const sprite = label(text, viewColour(v), 0.04 * size);
    sprite.name = `coverage-label-${v.id}`;
    sprite.position.copy(node.getWorldPosition(new THREE.Vector3()))
      .add(new THREE.Vector3(0, 0.03 * size, 0));
    group.add(sprite);
  }
  // the tour: views in visiting order
  const points = tourOrder.map((id) => frusta.get(id)).filter(Boolean)
    .map((n) => n.getWorldPosition(new THREE.Vector3()));
  if (points.length > 1) {
    const line = new THREE.Line(new THREE.BufferGeometry().setFromPoints(points),
      new THREE.LineDashedMaterial({ color: TOUR, dashSize: 0.02 * size, gapSize: 0.01 * size,
        depthTest: false }));
    line.computeLineDistances();
    line.name = "coverage-tour";
    line.renderOrder = 9;
    group.add(line);
  }
  return group;
}

// The panel section (made here, so index.html stays as the plan page has it).
function panel(result, tour, robotError, view) {
  let section = document.querySelector("#coverage-section");
  if (!section) {
    section = document.createElement("section");
    section.id = "coverage-section";
    section.setAttribute("aria-labelledby", "coverage-title");
    document.querySelector("#panel").append(section);
  }
  section.replaceChildren();
  const h2 = document.createElement("h2");
  h2.id = "coverage-title";
  h2.textContent = "Coverage";
  const summary = document.createElement("p");
  summary.id = "coverage-summary";
  const seen = new Set(result.views.flatMap((v) => v.targets));
  summary.textContent = `${result.views.length} view(s) see ${seen.size} of ${result.targets.length} ` +
    `targets; set cover ${result.status}.`;
  const views = document.createElement("ol");
  views.id = "coverage-views";
  views.setAttribute("aria-label", "Views in tour order");
  const order = tour ? tour.order : result.views.map((v) => v.id);
  for (const id of [...order, ...result.views.map((v) => v.id).filter((id) => !order.includes(id))]) {
    const v = result.views.find((w) => w.id === id);
    const li = document.createElement("li");
    li.dataset.view = v.id;
    const sw = document.createElement("span");
    sw.className = "swatch";
    sw.style.background = hex(targetColour(v.targets.length ? Math.min(...v.targets) : 0));
    li.append(sw, ` ${v.id}: targets ${v.targets.join(", ")}` +
      (order.includes(id) ? "" : " (not on the tour: unreachable)"));
    views.append(li);
  }
  const tourP = document.createElement("p");
  tourP.id = "coverage-tour";
  tourP.textContent = tour
    ? `Tour (crr): ${tour.order.join(" → ")}; travel ${tour.travel_time_s.toFixed(2)} s ` +
      `(views' order ${tour.given_order_travel_time_s.toFixed(2)} s; ${tour.method}).`
    : `No robot tour: ${robotError || "no reachable view"}.`;
  const unseen = document.createElement("ul");
  unseen.id = "coverage-unseen";
  unseen.setAttribute("aria-label", "Unseen targets");
  for (const u of result.unseen) {
    const li = document.createElement("li");
    li.textContent = `target ${u.target}: ${u.reason} — ${u.message}`;
    unseen.append(li);
  }
  const regions = document.createElement("label");
  const box = document.createElement("input");
  box.type = "checkbox";
  box.id = "show-coverage-regions";
  box.addEventListener("change", () => {
    view.scene.traverse((o) => { if (o.name.startsWith("coverage-region-")) o.visible = box.checked; });
    view.render();
  });
  regions.append(box, " viewing regions");
  section.append(h2, summary, views, tourP);
  if (result.unseen.length) {
    const h3 = document.createElement("h3");
    h3.textContent = "Unseen targets";
    section.append(h3, unseen);
  }
  section.append(regions);
  section.hidden = false;
  for (const id of ["#target-section", "#workspace-section", "#plan-section"]) {
    const s = document.querySelector(id);
    if (s) s.hidden = true;
  }
}

// Point the page's camera at the part and every view (SceneView.frame frames the part and a
// plan's viewpoints only).
function frameAll(view, group) {
  const box = view.partBox().expandByObject(group);
  if (box.isEmpty()) return;
  const centre = box.getCenter(new THREE.Vector3());
  const radius = box.getSize(new THREE.Vector3()).length() / 2;
  const dist = radius / Math.sin(THREE.MathUtils.degToRad(view.camera.fov / 2)) * 1.1;
  view.camera.near = dist / 1000;
  view.camera.far = dist * 100;
  view.camera.updateProjectionMatrix();
  view.camera.up.set(0, 1, 0);
  view.camera.position.copy(centre).addScaledVector(new THREE.Vector3(1, 0.9, 1.3).normalize(), dist);
  view.controls.target.copy(centre);
  view.controls.update();
  view.render();
}

// Open coverage `id`: ctx has the page's api, view (SceneView), showPart(part), setStatus.
export async function openCoverage(ctx, id) {
  const { api, view, showPart, setStatus } = ctx;
  const state = { id, status: null, events: [], result: null, tour: null, robotError: null };
  window.visplanCoverage = Object.freeze({
    status: () => state.status,
    events: () => state.events.map((e) => ({ ...e })),
    result: () => state.result && JSON.parse(JSON.stringify(state.result)),
    tour: () => state.tour && JSON.parse(JSON.stringify(state.tour)),
    sceneNames: () => view.sceneNames().filter((n) => n.startsWith("coverage")),
    // the drawn colour (#rrggbb) of every coverage object with a mesh, by name
    colours: () => {
      const out = {};
      view.scene.getObjectByName("coverage")?.traverse((o) => {
        if (o.isMesh && o.parent && o.parent.name.startsWith("coverage-") && !out[o.parent.name]) {
          out[o.parent.name] = `#${o.material.color.getHexString()}`;
        } else if (o.isMesh && o.name.startsWith("coverage-") && !out[o.name]) {
          out[o.name] = `#${o.material.color.getHexString()}`;
        }
      });
      return out;
    },
    // client pixel of the centre of a view's frustum marker (null when there is none)
    viewPixel: (viewId) => {
      const node = view.scene.getObjectByName(`coverage-${viewId}`);
      if (!node) return null;
      const p = new THREE.Box3().setFromObject(node).getCenter(new THREE.Vector3())
        .project(view.camera);
      const rect = view.renderer.domElement.getBoundingClientRect();
      return { x: rect.left + (p.x + 1) / 2 * rect.width, y: rect.top + (1 - p.y) / 2 * rect.height };
    },
  });
  const cov = await api.json(`/v1/coverages/${id}`);
  const part = await api.json(`/v1/parts/${cov.part_id}`).catch((e) => {
    throw new Error(`The part ${cov.part_id} of coverage ${id} is gone (${e.message}).`);
  });
  await showPart(part);
  setStatus(`Coverage ${id}: following its progress…`);
  let final = cov;
  while (!["succeeded", "failed", "canceled"].includes(final.status)) {
    state.status = final.status;
    state.events.push({ status: final.status, progress: final.progress });
    await new Promise((r) => setTimeout(r, 300));
    final = await api.json(`/v1/coverages/${id}`);
  }
  state.status = final.status;
  if (final.status === "failed") {
    throw new Error(`Coverage ${id} failed: ${final.error ? `${final.error.kind}: ${final.error.message}` : "no reason given"}`);
  }
  if (final.status === "canceled") { setStatus(`Coverage ${id} was canceled.`); return; }
  const [result, glb] = await Promise.all([api.json(`/v1/coverages/${id}/result`),
    api.arrayBuffer(`/v1/coverages/${id}/coverage.glb`)]);
  state.result = result;
  try {
    const prog = await api.json(`/v1/coverages/${id}/robot-program?robot=crr&planning_scene=false`);
    state.tour = prog.tour;
  } catch (e) {
    state.robotError = e.message;
  }
  const old = view.scene.getObjectByName("coverage");
  if (old) view.scene.remove(old);
  const group = buildScene(await parseGlb(glb), result, state.tour ? state.tour.order : []);
  view.scene.add(group);
  panel(result, state.tour, state.robotError, view);
  frameAll(view, group);
  setStatus(`Coverage ${id} succeeded: ${result.views.length} view(s), set cover ${result.status}` +
    (result.unseen.length ? `, ${result.unseen.length} target(s) unseen.` : "."));
}
