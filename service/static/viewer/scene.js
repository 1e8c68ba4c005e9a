// The 3-D view of the visplan viewer: the part (picked by planar face), the workspace box,
// and a plan's regions and viewpoint frusta from regions.glb. Geometry arrives in glTF
// frame (metres, Y up); the part's own frame (its units, Z up) is mapped with the
// conversion matrix the server writes into the GLB's scene extras.
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";
import { OrbitControls } from "three/addons/controls/OrbitControls.js";

// Okabe-Ito colours: told apart with every common colour-vision deficiency.
export const COLOURS = {
  part: 0xb8b8b8,
  hover: 0x56b4e9,        // sky blue
  target: 0xf0e442,       // yellow
  visible: 0x0072b2,      // blue: where the camera may go
  occluded: 0xe69f00,     // orange: where the target is hidden
  occluder: 0x999999,
  frustum: 0xcc79a7,      // reddish purple
  selected: 0x000000,
  workspace: 0x009e73,    // bluish green
};

// The camera path of a viewpoint in the robot program: told apart by line style and
// arrowheads first, colour second (dash lengths are fractions of the part's size).
export const PATH_STYLES = {
  transit: { colour: 0x666666, dash: 0.006, gap: 0.006 },            // dotted grey
  approach: { colour: 0xd55e00, arrow: true },                       // solid vermillion, arrow in
  view: { colour: 0xd55e00, dash: 0.03, gap: 0.012, ball: true },     // long dashes, camera ball
  retreat: { colour: 0x000000, dash: 0.012, gap: 0.008, arrow: true }, // dashed black, arrow out
};

const FACE_ATTRIBUTE = "_face_id";  // GLTFLoader lower-cases the GLB's _FACE_ID

// A polyline drawn thick: cylinders along it, only where a dash pattern (lengths in scene
// units, none: solid) is on; WebGL draws THREE.Line one pixel wide, too thin to see.
function tubeAlong(points, radius, colour, dash, gap) {
  const group = new THREE.Group();
  const geom = new THREE.CylinderGeometry(radius, radius, 1, 10, 1);
  const mat = new THREE.MeshBasicMaterial({ color: colour });
  const up = new THREE.Vector3(0, 1, 0);
  let phase = 0;
  for (let i = 0; i + 1 < points.length; i++) {
    const a = points[i];
    const len = a.distanceTo(points[i + 1]);
    if (!(len > 0)) continue;
    const dir = points[i + 1].clone().sub(a).divideScalar(len);
    for (let s = 0; s < len;) {
      let on = true, left = len - s;
      if (dash) {
        const p = phase % (dash + gap);
        on = p < dash;
        left = on ? dash - p : dash + gap - p;
      }
      const step = Math.max(Math.min(left, len - s), 1e-9);
      if (on) {
        const piece = new THREE.Mesh(geom, mat);
        piece.scale.set(1, step, 1);
        piece.quaternion.setFromUnitVectors(up, dir);
        piece.position.copy(a).addScaledVector(dir, s + step / 2);
        group.add(piece);
      }
      s += step;
      phase += step;
    }
  }
  return group;
}

function parseGlb(buffer) {
  return new Promise((resolve, reject) => {
    new GLTFLoader().parse(buffer, "", resolve, (e) => reject(new Error(
      `the server's GLB could not be read: ${e && e.message ? e.message : e}`)));
  });
}

function disposeTree(obj) {
  obj.traverse((o) => {
    if (o.geometry) o.geometry.dispose();
    if (o.material) [].concat(o.material).forEach((m) => m.dispose());
  });
}

export class SceneView {
  constructor(container) {
    this.container = container;
    this.renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    this.renderer.setPixelRatio(window.devicePixelRatio || 1);
    this.renderer.setClearColor(0xf4f4f2);
    container.appendChild(this.renderer.domElement);
    this.renderer.domElement.setAttribute("aria-label",
      "3-D view of the part; drag to orbit, wheel to zoom, click a face to make it the target; " +
      "with the keyboard: arrows pan, Shift+arrows orbit, + and - zoom");
    this.renderer.domElement.tabIndex = 0;  // focusable: the keys below work on it
    this.scene = new THREE.Scene();
    this.camera = new THREE.PerspectiveCamera(40, 1, 0.0001, 100);
    this.camera.position.set(0.3, 0.3, 0.3);
    this.controls = new OrbitControls(this.camera, this.renderer.domElement);
    this.controls.addEventListener("change", () => this.render());
    this.controls.listenToKeyEvents(this.renderer.domElement);
    this.renderer.domElement.addEventListener("keydown", (ev) => {
      const f = { "+": 0.8, "=": 0.8, "-": 1.25, "_": 1.25 }[ev.key];
      if (!f) return;
      ev.preventDefault();
      const t = this.controls.target;
      this.camera.position.sub(t).multiplyScalar(f).add(t);
      this.controls.update();
      this.render();
    });
    this.scene.add(new THREE.HemisphereLight(0xffffff, 0x808080, 2.0));
    const sun = new THREE.DirectionalLight(0xffffff, 1.5);
    sun.position.set(1, 2, 1.5);
    this.scene.add(sun);
    this.raycaster = new THREE.Raycaster();
    this.part = null;          // THREE.Mesh of the part (with the face id attribute)
    this.faceTriangles = null; // Map face id -> [triangle indices]
    this.partToGltf = new THREE.Matrix4();
    this.overlays = {};        // hover / target highlight meshes
    this.workspaceBox = null;
    this.result = null;        // THREE.Group of regions.glb nodes
    this.occluderParts = new THREE.Group();  // extra occluder parts, by "occluder-<id>"
    this.occluderParts.name = "occluder-parts";
    this.scene.add(this.occluderParts);
    this.viewpoints = new Map(); // id -> Object3D
    this.selectedViewpoint = null;
    this.cameraPath = null;    // THREE.Group "camera-path" of the selected viewpoint
    this.pathShown = true;
    this.renderPending = false;
    new ResizeObserver(() => this.resize()).observe(container);
    this.resize();
  }

  resize() {
    const w = Math.max(this.container.clientWidth, 1);
    const h = Math.max(this.container.clientHeight, 1);
    this.renderer.setSize(w, h, false);
    this.renderer.domElement.style.width = "100%";
    this.renderer.domElement.style.height = "100%";
    this.camera.aspect = w / h;
    this.camera.updateProjectionMatrix();
    this.render();
  }

  render() {
    if (this.renderPending) return;
    this.renderPending = true;
    requestAnimationFrame(() => {
      this.renderPending = false;
      this.renderer.render(this.scene, this.camera);
    });
  }

  // ------------------------------------------------------------------------- the part
  async loadPart(buffer) {
    const gltf = await parseGlb(buffer);
    let mesh = null;
    gltf.scene.traverse((o) => { if (o.isMesh && !mesh) mesh = o; });
    if (!mesh) throw new Error("the part's GLB has no mesh");
    const attr = mesh.geometry.getAttribute(FACE_ATTRIBUTE);
    if (!attr) throw new Error("the part's GLB has no _FACE_ID attribute");
    this.clearPart();
    this.clearResult();
    const conv = gltf.scene.userData?.conversion?.part_to_gltf;
    this.partToGltf = new THREE.Matrix4();
    if (conv) this.partToGltf.set(...conv.flat());
    this.metresPerUnit = gltf.scene.userData?.conversion?.metres_per_part_unit ?? 1;
    mesh.updateWorldMatrix(true, false);
    mesh.geometry.applyMatrix4(mesh.matrixWorld);
    mesh.removeFromParent();
    mesh.position.set(0, 0, 0); mesh.rotation.set(0, 0, 0); mesh.scale.set(1, 1, 1);
    mesh.updateMatrix();
    mesh.material = new THREE.MeshStandardMaterial({
      color: COLOURS.part, metalness: 0.1, roughness: 0.8, side: THREE.DoubleSide,
      polygonOffset: true, polygonOffsetFactor: 1, polygonOffsetUnits: 1 });
    mesh.name = "part";
    if (this.seeThrough) { mesh.material.transparent = true; mesh.material.opacity = 0.25; mesh.material.depthWrite = false; }
    const index = mesh.geometry.index;
    const faces = new Map();
    const triCount = index ? index.count / 3 : attr.count / 3;
    for (let t = 0; t < triCount; t++) {
      const v = index ? index.getX(3 * t) : 3 * t;
      const id = Math.round(attr.getX(v));
      if (!faces.has(id)) faces.set(id, []);
      faces.get(id).push(t);
    }
    this.part = mesh;
    this.faceTriangles = faces;
    this.scene.add(mesh);
    this.frame();
    return { faceCount: faces.size, triangles: triCount };
  }

  clearPart() {
    for (const key of Object.keys(this.overlays)) this.setOverlay(key, null);
    if (this.part) { this.scene.remove(this.part); disposeTree(this.part); }
    this.part = null;
    this.faceTriangles = null;
  }

  // An extra occluder part (its mesh.glb), drawn grey, not pickable.
  async addOccluder(id, buffer) {
    const gltf = await parseGlb(buffer);
    const group = new THREE.Group();
    group.name = `occluder-${id}`;
    const meshes = [];
    gltf.scene.updateMatrixWorld(true);
    gltf.scene.traverse((o) => { if (o.isMesh) meshes.push(o); });
    for (const m of meshes) {
      m.geometry.applyMatrix4(m.matrixWorld);
      m.removeFromParent();
      m.position.set(0, 0, 0); m.rotation.set(0, 0, 0); m.scale.set(1, 1, 1);
      m.material = new THREE.MeshStandardMaterial({ color: COLOURS.occluder,
        side: THREE.DoubleSide, roughness: 0.8 });
      group.add(m);
    }
    this.removeOccluder(id);
    this.occluderParts.add(group);
    this.applySeeThrough();
    this.render();
  }

  removeOccluder(id) {
    const old = this.occluderParts.getObjectByName(`occluder-${id}`);
    if (old) { this.occluderParts.remove(old); disposeTree(old); }
    this.render();
  }

  clearOccluders() {
    for (const child of [...this.occluderParts.children]) {
      this.occluderParts.remove(child);
      disposeTree(child);
    }
    this.render();
  }

  // A box of the part in glTF frame.
  partBox() {
    const box = new THREE.Box3();
    if (this.part) box.setFromObject(this.part);
    return box;
  }

  // The part and, with a result, its viewpoints: what the camera frames.
  frameBox() {
    const box = this.partBox();
    for (const node of this.viewpoints.values()) box.expandByObject(node);
    return box;
  }

  frame(direction = new THREE.Vector3(1, 0.9, 1.3), box = this.frameBox()) {
    if (box.isEmpty()) return;
    const centre = box.getCenter(new THREE.Vector3());
    const radius = box.getSize(new THREE.Vector3()).length() / 2;
    const dist = radius / Math.sin(THREE.MathUtils.degToRad(this.camera.fov / 2)) * 1.1;
    this.camera.near = dist / 1000;
    this.camera.far = dist * 100;
    this.camera.updateProjectionMatrix();
    this.camera.position.copy(centre).addScaledVector(direction.clone().normalize(), dist);
    // looking straight down, the default up (Y) is parallel to the view: use the part's -Y
    if (Math.abs(direction.clone().normalize().y) > 0.999) this.camera.up.set(0, 0, -1);
    else this.camera.up.set(0, 1, 0);
    this.controls.target.copy(centre);
    this.controls.update();
    this.render();
  }

  // Look along a direction given in the part's frame (e.g. [0, 0, -1]: from above).
  viewAlong(partDirection) {
    const d = new THREE.Vector3(...partDirection).transformDirection(this.partToGltf);
    this.frame(d.negate());
  }

  // The planar face under a pixel (client coordinates), or null.
  faceAt(clientX, clientY) {
    if (!this.part) return null;
    const hit = this.intersect(clientX, clientY, [this.part])[0];
    if (!hit) return null;
    const attr = this.part.geometry.getAttribute(FACE_ATTRIBUTE);
    return Math.round(attr.getX(hit.face.a));
  }

  intersect(clientX, clientY, objects) {
    const rect = this.renderer.domElement.getBoundingClientRect();
    const ndc = new THREE.Vector2(((clientX - rect.left) / rect.width) * 2 - 1,
      -((clientY - rect.top) / rect.height) * 2 + 1);
    this.raycaster.setFromCamera(ndc, this.camera);
    return this.raycaster.intersectObjects(objects.filter((o) => o && o.visible), true);
  }

  // Highlight a face (kind "hover" or "target"); null removes it.
  setOverlay(kind, faceId) {
    const old = this.overlays[kind];
    if (old) { this.scene.remove(old); disposeTree(old); delete this.overlays[kind]; }
    if (faceId === null || faceId === undefined || !this.part) { this.render(); return; }
    const tris = this.faceTriangles.get(faceId);
    if (!tris) { this.render(); return; }
    const src = this.part.geometry;
    const pos = src.getAttribute("position");
    const index = src.index;
    const out = new Float32Array(tris.length * 9);
    let k = 0;
    for (const t of tris) {
      for (let j = 0; j < 3; j++) {
        const v = index ? index.getX(3 * t + j) : 3 * t + j;
        out[k++] = pos.getX(v); out[k++] = pos.getY(v); out[k++] = pos.getZ(v);
      }
    }
    const geom = new THREE.BufferGeometry();
    geom.setAttribute("position", new THREE.BufferAttribute(out, 3));
    const mat = new THREE.MeshBasicMaterial({
      color: kind === "target" ? COLOURS.target : COLOURS.hover, side: THREE.DoubleSide,
      transparent: kind === "hover", opacity: kind === "hover" ? 0.8 : 1,
      polygonOffset: true, polygonOffsetFactor: kind === "target" ? -2 : -3,
      polygonOffsetUnits: kind === "target" ? -2 : -3, depthWrite: false });
    const mesh = new THREE.Mesh(geom, mat);
    mesh.name = kind === "target" ? "target-face" : "hover-face";
    mesh.renderOrder = kind === "target" ? 2 : 3;
    this.overlays[kind] = mesh;
    this.scene.add(mesh);
    this.render();
  }

  setPartSeeThrough(on) {
    this.seeThrough = on;
    this.applySeeThrough();
    this.render();
  }

  // The part and the occluder parts opaque, or see-through.
  applySeeThrough() {
    const on = !!this.seeThrough;
    const objects = [this.part, this.occluderParts].filter(Boolean);
    for (const obj of objects) obj.traverse((o) => {
      if (!o.isMesh) return;
      o.material.transparent = on;
      o.material.opacity = on ? 0.25 : 1;
      o.material.depthWrite = !on;
      o.material.needsUpdate = true;
    });
  }

  // ---------------------------------------------------------------------- workspace
  setWorkspace(min, max) {
    if (this.workspaceBox) { this.scene.remove(this.workspaceBox); disposeTree(this.workspaceBox); }
    this.workspaceBox = null;
    if (!min || !max || min.some((v, i) => !(v < max[i]))) { this.render(); return; }
    const box = new THREE.Box3(new THREE.Vector3(...min), new THREE.Vector3(...max))
      .applyMatrix4(this.partToGltf);
    this.workspaceBox = new THREE.Box3Helper(box, COLOURS.workspace);
    this.workspaceBox.name = "workspace";
    this.scene.add(this.workspaceBox);
    this.render();
  }

  // ------------------------------------------------------------------------- results
  // regions.glb: the regions, the target and the viewpoint frusta; its occluder_<k> nodes
  // are drawn only for k not in drawnOccluders (those are shown by addOccluder already).
  async loadResult(buffer, viewpointIds, drawnOccluders = new Set()) {
    const gltf = await parseGlb(buffer);
    this.clearResult();
    const group = new THREE.Group();
    group.name = "result";
    const wanted = new Set(viewpointIds);
    const nodes = [];
    gltf.scene.traverse((o) => { if (o !== gltf.scene && o.parent === gltf.scene) nodes.push(o); });
    for (const node of nodes) {
      node.removeFromParent();
      const name = node.name;
      // the picked part and the occluder parts (addOccluder) are already drawn
      const k = name.startsWith("occluder_") ? Number(name.slice(9)) : null;
      if (name === "part" || (k !== null && drawnOccluders.has(k))) { disposeTree(node); continue; }
      if (wanted.has(name)) {
        this.styleFrustum(node, false);
        this.viewpoints.set(name, node);
        group.add(node);
      } else if (name === "visible_region" || name === "occluded_region") {
        const colour = name === "visible_region" ? COLOURS.visible : COLOURS.occluded;
        node.traverse((o) => {
          if (!o.isMesh) return;
          o.material = new THREE.MeshStandardMaterial({
            color: colour, transparent: true, opacity: name === "visible_region" ? 0.35 : 0.3,
            depthWrite: false, side: THREE.DoubleSide, roughness: 0.9 });
          o.renderOrder = 4;
        });
        group.add(node);
      } else if (name === "target") {
        node.traverse((o) => {
          if (o.isMesh) o.material = new THREE.MeshBasicMaterial({
            color: COLOURS.target, side: THREE.DoubleSide, polygonOffset: true,
            polygonOffsetFactor: -2, polygonOffsetUnits: -2 });
        });
        group.add(node);
      } else if (k !== null) {  // an occluder whose part is gone: the plan's copy
        node.traverse((o) => {
          if (o.isMesh) o.material = new THREE.MeshStandardMaterial({
            color: COLOURS.occluder, side: THREE.DoubleSide, roughness: 0.8 });
        });
        node.name = `occluder-plan-${k}`;
        this.occluderParts.add(node);
      } else {
        disposeTree(node);  // nothing else is written today
      }
    }
    this.result = group;
    this.scene.add(group);
    this.frame();
  }

  styleFrustum(node, selected) {
    node.traverse((o) => {
      if (!o.isMesh) return;
      if (o.material) o.material.dispose();
      o.material = new THREE.MeshBasicMaterial({
        color: selected ? COLOURS.selected : COLOURS.frustum, transparent: true,
        opacity: selected ? 0.95 : 0.8, side: THREE.DoubleSide, depthTest: true });
      o.renderOrder = 5;
    });
  }

  // The robot's camera path for one viewpoint: segments [{kind, points}] with points in
  // the part's frame and units, kind one of PATH_STYLES; null or [] removes it. Each segment
  // is a line "camera-path-<kind>" (with its arrowhead or ball as children).
  setCameraPath(segments) {
    if (this.cameraPath) { this.scene.remove(this.cameraPath); disposeTree(this.cameraPath); }
    this.cameraPath = null;
    if (!segments || !segments.length) { this.render(); return; }
    const group = new THREE.Group();
    group.name = "camera-path";
    // sizes from the part and its viewpoints (a far start of the program would thicken all)
    const size = this.frameBox().getSize(new THREE.Vector3()).length() || 1;
    for (const seg of segments) {
      const style = PATH_STYLES[seg.kind];
      const pts = seg.points.map((p) => new THREE.Vector3(...p).applyMatrix4(this.partToGltf));
      if (!style || pts.length < 2) continue;
      const mat = style.dash
        ? new THREE.LineDashedMaterial({ color: style.colour, dashSize: style.dash * size,
          gapSize: style.gap * size })
        : new THREE.LineBasicMaterial({ color: style.colour });
      const line = new THREE.Line(new THREE.BufferGeometry().setFromPoints(pts), mat);
      if (style.dash) line.computeLineDistances();
      line.name = `camera-path-${seg.kind}`;
      line.renderOrder = 6;
      const tube = tubeAlong(pts, (seg.kind === "retreat" ? 0.004 : 0.0028) * size, style.colour,
        style.dash && style.dash * size, style.dash && style.gap * size);
      tube.name = `camera-path-${seg.kind}-tube`;
      line.add(tube);
      if (style.arrow) {
        const end = pts[pts.length - 1];
        const dir = end.clone().sub(pts[pts.length - 2]).normalize();
        const cone = new THREE.Mesh(new THREE.ConeGeometry(0.008 * size, 0.03 * size, 16),
          new THREE.MeshBasicMaterial({ color: style.colour }));
        cone.quaternion.setFromUnitVectors(new THREE.Vector3(0, 1, 0), dir);
        cone.position.copy(end).addScaledVector(dir, -0.015 * size);  // its tip on the end
        cone.name = `camera-path-${seg.kind}-arrow`;
        line.add(cone);
      }
      if (style.ball) {
        const ball = new THREE.Mesh(new THREE.SphereGeometry(0.008 * size, 16, 12),
          new THREE.MeshBasicMaterial({ color: style.colour }));
        ball.position.copy(pts[0]);
        ball.name = `camera-path-${seg.kind}-camera`;
        line.add(ball);
      }
      group.add(line);
    }
    group.visible = this.pathShown;
    this.cameraPath = group;
    this.scene.add(group);
    this.render();
  }

  // Frame the part and the whole camera path, looking from where the camera is now.
  framePath() {
    if (!this.cameraPath) return;
    const box = this.partBox().union(new THREE.Box3().setFromObject(this.cameraPath));
    this.frame(this.camera.position.clone().sub(this.controls.target), box);
  }

  // The drawn camera path read back from the scene: kind -> points in the part's frame.
  cameraPathPoints() {
    if (!this.cameraPath) return null;
    const toPart = this.partToGltf.clone().invert();
    const out = {};
    for (const line of this.cameraPath.children) {
      const pos = line.geometry.getAttribute("position");
      const pts = [];
      for (let i = 0; i < pos.count; i++) {
        pts.push(new THREE.Vector3().fromBufferAttribute(pos, i).applyMatrix4(toPart).toArray());
      }
      out[line.name.replace("camera-path-", "")] = pts;
    }
    return out;
  }

  // How each drawn segment looks: kind -> { dashed, colour (hex), arrow, ball }.
  cameraPathStyle() {
    if (!this.cameraPath) return null;
    const out = {};
    for (const line of this.cameraPath.children) {
      out[line.name.replace("camera-path-", "")] = {
        dashed: !!line.material.isLineDashedMaterial, colour: line.material.color.getHex(),
        arrow: line.children.some((c) => c.name.endsWith("-arrow")),
        ball: line.children.some((c) => c.name.endsWith("-camera")) };
    }
    return out;
  }

  clearResult() {
    this.setCameraPath(null);
    if (this.result) { this.scene.remove(this.result); disposeTree(this.result); }
    for (const c of [...this.occluderParts.children]) {
      if (c.name.startsWith("occluder-plan-")) { this.occluderParts.remove(c); disposeTree(c); }
    }
    this.result = null;
    this.viewpoints = new Map();
    this.selectedViewpoint = null;
    this.render();
  }

  setShown(name, on) {
    if (name === "camera-path") this.pathShown = on;
    const obj = name === "camera-path" ? [this.cameraPath]
      : name === "viewpoints" ? [...this.viewpoints.values()]
      : name === "workspace" ? [this.workspaceBox]
      : [this.result?.getObjectByName(name)];
    for (const o of obj) if (o) o.visible = on;
    this.render();
  }

  viewpointAt(clientX, clientY) {
    const hit = this.intersect(clientX, clientY, [...this.viewpoints.values()])[0];
    if (!hit) return null;
    let o = hit.object;
    while (o && !this.viewpoints.has(o.name)) o = o.parent;
    return o ? o.name : null;
  }

  selectViewpoint(id) {
    if (this.selectedViewpoint) {
      const old = this.viewpoints.get(this.selectedViewpoint);
      if (old) this.styleFrustum(old, false);
    }
    this.selectedViewpoint = id;
    const node = id ? this.viewpoints.get(id) : null;
    if (node) this.styleFrustum(node, true);
    this.render();
  }

  // -------------------------------------------------------------------- for tests/tools
  // Is the named object drawn (it and its parents visible)? null when there is none.
  isShown(name) {
    let o = this.scene.getObjectByName(name);
    if (!o) return null;
    for (; o; o = o.parent) if (!o.visible) return false;
    return true;
  }

  partOpacity() { return this.part ? (this.part.material.transparent ? this.part.material.opacity : 1) : null; }

  sceneNames() {
    const names = [];
    this.scene.traverse((o) => { if (o.name) names.push(o.name); });
    return names;
  }

  // Client pixel of a point given in the part's frame, or null when behind the camera.
  project(partPoint) {
    const p = new THREE.Vector3(...partPoint).applyMatrix4(this.partToGltf).project(this.camera);
    if (p.z > 1 || p.z < -1) return null;
    const rect = this.renderer.domElement.getBoundingClientRect();
    return { x: rect.left + (p.x + 1) / 2 * rect.width, y: rect.top + (1 - p.y) / 2 * rect.height };
  }

  // A client pixel where a click selects this viewpoint's frustum (it is the nearest
  // frustum there), or null when none is: tried at points inside each of its triangles.
  viewpointPixel(id) {
    const node = this.viewpoints.get(id);
    if (!node) return null;
    const rect = this.renderer.domElement.getBoundingClientRect();
    const candidates = [];
    node.updateWorldMatrix(true, true);
    node.traverse((o) => {
      if (!o.isMesh) return;
      const pos = o.geometry.getAttribute("position");
      const index = o.geometry.index;
      const n = index ? index.count : pos.count;
      const v = [new THREE.Vector3(), new THREE.Vector3(), new THREE.Vector3()];
      for (let t = 0; t < n; t += 3) {
        for (let j = 0; j < 3; j++) {
          v[j].fromBufferAttribute(pos, index ? index.getX(t + j) : t + j).applyMatrix4(o.matrixWorld);
        }
        for (const w of [[1, 1, 1], [4, 1, 1], [1, 4, 1], [1, 1, 4]]) {
          const p = new THREE.Vector3().addScaledVector(v[0], w[0]).addScaledVector(v[1], w[1])
            .addScaledVector(v[2], w[2]).divideScalar(w[0] + w[1] + w[2]).project(this.camera);
          candidates.push({ x: rect.left + (p.x + 1) / 2 * rect.width,
            y: rect.top + (1 - p.y) / 2 * rect.height });
        }
      }
    });
    return candidates.find((c) => c.x > rect.left && c.x < rect.right && c.y > rect.top &&
      c.y < rect.bottom && this.viewpointAt(c.x, c.y) === id) || null;
  }
}
