// kagura 3D stage (issue 16): the performer screen's three views (deck A, the mix, deck B) and the
// audience view drawn in WebGL with three.js, vendored in ./vendor (no CDN, no network at run time).
//
// Each view is a scene of its own: a floor grid, lights, the beat flash (a ring on the floor and a
// light that pulse on each beat, red on the downbeat, as the beat bars) and the character, orbited
// by mouse drag (double-click resets the camera). The character is a mannequin built from the
// skeleton the server sends: a cylinder per bone and a sphere per joint, posed each frame from the
// frame's joint positions (the frame carries positions only; a cylinder needs no twist, so the
// positions pose it exactly). It reads the frames view.js receives (window.kaguraView.state) on its
// own requestAnimationFrame and only draws a view when its frame or camera changed.
//
// The skinned character: when the live graph names one (view.dance's `character`, a .glb served as
// /character.glb), each view draws it instead of the mannequin once it has loaded (GLTFLoader, one
// parse per view). It is posed by bone directions, as kagura.nodes.motion.retarget: the skeleton
// message carries the dancer's and the character's skeleton profiles (role -> joint name) and the
// role bones; each mapped glTF bone is swung, in world space, onto the direction the dancer's bone
// points, the hips get a whole orientation from their lateral axis and the line to the chest, and
// the character is scaled to the dancer's leg length with its hips on the dancer's and its lowest
// foot on the dancer's lowest. Where no profile fits either skeleton the mannequin stays, and the
// views say why.
//
// Fallback: without WebGL2 (or with ?stage=2d, or when the context is lost) the 2D stick figures
// of view.js draw as before; view.js asks `window.kaguraStage3d.active` before drawing a figure.
import * as THREE from "./vendor/three.module.min.js";
import { OrbitControls } from "./vendor/OrbitControls.min.js";
import { GLTFLoader } from "./vendor/GLTFLoader.min.js";

const KEYS = ["A", "mix", "B"];
const COLOURS = { A: 0x2ec4b6, B: 0xffb020, mix: 0xf2f4f8 };
// beat flash colours: the beat bars' (view.css #beatbars): red on count 1, pale blue otherwise
const FLASH = { down: 0xff4d4f, beat: 0x7fa8ff };
const FOV = 35; // degrees, vertical

const api = {
  active: false, reason: "", views: {}, renderer: "", software: false,
  stats: { rendered: 0, renderMs: 0 },
  // the skinned character: status "" (none named), "loading", "ready", "mannequin" (why in note)
  character: { url: null, status: "", note: "" },
};
window.kaguraStage3d = api;

/** null without WebGL2, else the GL renderer's name ("" when the browser hides it). */
function webGL2Renderer() {
  try {
    const gl = document.createElement("canvas").getContext("webgl2");
    if (!gl) return null;
    const info = gl.getExtension("WEBGL_debug_renderer_info");
    const name = info ? String(gl.getParameter(info.UNMASKED_RENDERER_WEBGL)) : "";
    const lose = gl.getExtension("WEBGL_lose_context");
    if (lose) lose.loseContext(); // the probe's context: give it back now, not at GC
    return name;
  } catch (e) {
    return null;
  }
}

// --------------------------------------------------------------------------- the mannequin
/** A joint name's words, lower case, digits dropped: "CC_Base_L_Mid1" -> [cc, base, l, mid],
 * "mixamorig:LeftUpLeg" -> [mixamorig, left, up, leg], "LThumb" -> [l, thumb]. */
function words(name) {
  return name.replace(/([a-z0-9])([A-Z])/g, "$1 $2").replace(/([A-Z])([A-Z][a-z])/g, "$1 $2")
    .toLowerCase().split(/[^a-z]+/).filter(Boolean);
}

// Radii as fractions of the character's height: the torso chain thickest, fingers thinnest; the
// face's bones (jaw, eyes, tongue: in captured skeletons) stay inside the skull
const RADII = [
  [/^(thumb|index|mid|middle|ring|pinky|little|finger|fingers|carpal|metacarpal)$/, 0.007],
  [/^(jaw|tongue|teeth|eye|eyes|facial|brow|lip|lips|nose|cheek|eyelid)$/, 0.006],
  [/^(toe|toes|toebase|ball)$/, 0.014],
  [/^(hand|wrist|foot|ankle)$/, 0.02],
  [/^(breast|ribs)$/, 0.03],
  [/^(shoulder|clavicle|collar)$/, 0.026],
];

function boneRadius(name, side) {
  const w = words(name);
  for (const [re, r] of RADII) if (w.some((x) => re.test(x))) return r;
  return side === "C" ? 0.045 : 0.03;
}

const UNIT_CYLINDER = new THREE.CylinderGeometry(1, 1, 1, 14, 1, true);
const UNIT_SPHERE = new THREE.SphereGeometry(1, 18, 12);
const Y_AXIS = new THREE.Vector3(0, 1, 0);

function material(colour, factor) {
  const c = new THREE.Color(colour).multiplyScalar(factor);
  return new THREE.MeshStandardMaterial({ color: c, roughness: 0.55, metalness: 0.05 });
}

/** The mannequin of skeleton `sk` (view.js prepareSkeleton: names, parents, side, bones, head, n). */
function buildMannequin(sk, colour) {
  const group = new THREE.Group();
  // the right side darker, as in the 2D figures, so left and right read apart from any angle
  const mats = { L: material(colour, 1), C: material(colour, 0.92), R: material(colour, 0.72) };
  const side = sk.side;   // view.js's prepareSkeleton: "L", "R" or "C" from the name's words
  const bones = sk.bones.map(([p, j]) => {
    const r = boneRadius(sk.names[j], side[j]);
    const mesh = new THREE.Mesh(UNIT_CYLINDER, mats[side[j]]);
    group.add(mesh);
    return { p, j, r, mesh };
  });
  const jr = new Float32Array(sk.n).fill(0.006); // a joint as thick as its thickest bone
  for (const b of bones) { jr[b.p] = Math.max(jr[b.p], b.r); jr[b.j] = Math.max(jr[b.j], b.r); }
  const joints = Array.from({ length: sk.n }, (_, i) => {
    const mesh = new THREE.Mesh(UNIT_SPHERE, mats[side[i]]);
    group.add(mesh);
    return { mesh, r: jr[i] * 1.04 };
  });
  let head = null;
  if (sk.head >= 0) {
    head = new THREE.Mesh(UNIT_SPHERE, mats.C);
    group.add(head);
  }
  return { group, bones, joints, head, mats };
}

const _a = new THREE.Vector3(), _b = new THREE.Vector3(), _d = new THREE.Vector3();

/** Pose the mannequin: `P` is (n, 3) metres flattened, `h` the character height (metres). */
function poseMannequin(m, sk, P, h) {
  for (let i = 0; i < sk.n; i++) {
    const j = m.joints[i];
    j.mesh.position.set(P[3 * i], P[3 * i + 1], P[3 * i + 2]);
    j.mesh.scale.setScalar(j.r * h);
  }
  for (const b of m.bones) {
    _a.set(P[3 * b.p], P[3 * b.p + 1], P[3 * b.p + 2]);
    _b.set(P[3 * b.j], P[3 * b.j + 1], P[3 * b.j + 2]);
    _d.subVectors(_b, _a);
    const len = _d.length();
    b.mesh.visible = len > 1e-6;
    if (!b.mesh.visible) continue;
    b.mesh.position.addVectors(_a, _b).multiplyScalar(0.5);
    b.mesh.quaternion.setFromUnitVectors(Y_AXIS, _d.divideScalar(len));
    b.mesh.scale.set(b.r * h, len, b.r * h);
  }
  if (m.head) {
    const hj = sk.head, p = sk.parents[hj];
    _b.set(P[3 * hj], P[3 * hj + 1], P[3 * hj + 2]);
    // the skull sits past the head joint, along the neck
    if (p >= 0) _d.set(P[3 * hj] - P[3 * p], P[3 * hj + 1] - P[3 * p + 1], P[3 * hj + 2] - P[3 * p + 2]).normalize();
    else _d.copy(Y_AXIS);
    m.head.position.copy(_b).addScaledVector(_d, 0.045 * h);
    m.head.scale.setScalar(0.065 * h);
  }
}

function disposeMannequin(m) {
  for (const k of Object.keys(m.mats)) m.mats[k].dispose();
}

// --------------------------------------------------------------------------- the skinned character
let glbFetch = { url: null, promise: null };

/** Why the character cannot be posed on skeleton `sk` ("" when it can). */
function characterProblem(sk) {
  const c = sk.character;
  if (!sk.profile) {
    return `no skeleton profile fits the dancer's joints (${sk.names.slice(0, 4).join(", ")} ...): the mannequin is shown`;
  }
  if (!c.profile) return `no skeleton profile fits ${c.name}'s joints: the mannequin is shown`;
  return "";
}

const _q = new THREE.Quaternion(), _q2 = new THREE.Quaternion(), _m = new THREE.Matrix4();
const _x = new THREE.Vector3(), _y = new THREE.Vector3(), _z = new THREE.Vector3();

/** The world rotation whose columns are `lateral`, `up` made orthogonal to it, and their cross
 * (retarget._frame), into `out`. */
function frameQuat(lateral, up, out) {
  _x.copy(lateral).normalize();
  _y.copy(up).addScaledVector(_x, -up.dot(_x)).normalize();
  _z.crossVectors(_x, _y);
  return out.setFromRotationMatrix(_m.makeBasis(_x, _y, _z));
}

/** The posing plan of a loaded glTF scene for skeleton `sk`: its bones in parent-first order with
 * their rest local and world rotations, what drives each (the hips, a role bone, or nothing), the
 * rest positions the hips frame and the leg length come from. */
function buildCharacter(gltf, sk, colour) {
  const group = new THREE.Group();
  const scene = gltf.scene;
  group.add(scene);
  group.updateMatrixWorld(true);
  const cp = sk.character.profile.joints, byName = {};
  let mesh = null;
  const tint = new THREE.Color(0xffffff).lerp(new THREE.Color(colour), 0.45);
  scene.traverse((o) => {
    if (o.isBone) byName[o.name] = o;
    if (o.isSkinnedMesh) {
      mesh = mesh || o;
      o.frustumCulled = false; // its bounds are the bind pose's; the dance moves it far from them
    }
    if (o.isMesh) {
      o.material = o.material.clone();
      o.material.color.multiply(tint);
    }
  });
  const bone = (name) => byName[THREE.PropertyBinding.sanitizeNodeName(name)] || byName[name];
  const roles = {};
  for (const r of Object.keys(cp)) roles[r] = bone(cp[r]);
  const missing = Object.keys(cp).filter((r) => !roles[r]);
  if (!mesh || missing.length) {
    return { error: `${sk.character.name}: ${mesh ? `no bone ${cp[missing[0]]}` : "no skinned mesh"}: the mannequin is shown` };
  }
  // its proportions are not the dancer's (Cesium Man's head is a third of his height): the views
  // fit the character's rest height, scaled as posed, not the dancer's
  const box = new THREE.Box3().setFromObject(scene, true);
  const restPos = (o) => o.getWorldPosition(new THREE.Vector3());
  const rest = {};
  for (const r of Object.keys(roles)) rest[r] = restPos(roles[r]);
  const si = {};
  for (const [r, n] of Object.entries(sk.profile.joints)) si[r] = sk.names.indexOf(n);
  // the first bone of a joint wins (retarget.BONES order): a rig without clavicles maps its
  // shoulders to the chest, which follows the chest -> neck line, not an arm
  const drive = new Map();
  drive.set(roles.hips, { hips: true });
  for (const [a, b] of sk.roleBones) {
    if (drive.has(roles[a])) continue;
    drive.set(roles[a], { a: si[a], b: si[b], restDir: rest[b].clone().sub(rest[a]).normalize(), role: a });
  }
  const order = [];
  const walk = (o) => { if (o.isBone) order.push(o); for (const ch of o.children) walk(ch); };
  walk(scene);
  const plan = order.map((o) => ({
    o, drive: drive.get(o) || null, parentIsBone: !!(o.parent && o.parent.isBone),
    parentWorld: o.parent ? o.parent.getWorldQuaternion(new THREE.Quaternion()) : new THREE.Quaternion(),
    restLocal: o.quaternion.clone(), restWorld: o.getWorldQuaternion(new THREE.Quaternion()),
    restWorldInv: o.getWorldQuaternion(new THREE.Quaternion()).invert(),
    world: new THREE.Quaternion(),
  }));
  const hipMid = rest.l_upper_leg.clone().add(rest.r_upper_leg).multiplyScalar(0.5);
  const restHipsInv = frameQuat(_a.subVectors(rest.r_upper_leg, rest.l_upper_leg),
    _b.subVectors(rest.chest, hipMid), new THREE.Quaternion()).invert();
  const legLen = (pos) => ["l", "r"].reduce((t, s) => t + pos(`${s}_upper_leg`).distanceTo(pos(`${s}_lower_leg`))
    + pos(`${s}_lower_leg`).distanceTo(pos(`${s}_foot`)), 0) / 2;
  // the bones the character drives (the dancer's bone -> the character's), for the read-back
  const mapped = [...drive.values()].filter((d) => !d.hips).map((d) => d.role);
  return {
    group, mesh, roles, plan, si, restHips: rest.hips.clone(), restHipsInv, legLen: legLen((r) => rest[r]),
    legLenOf: legLen, mapped, srcLeg: 0, restHeight: box.max.y - box.min.y, height: 0,
    bones: mesh.skeleton.bones,
  };
}

const _src = new THREE.Vector3(), _now = new THREE.Vector3(), _pw = new THREE.Quaternion();

/** Pose the character from `P` ((n, 3) metres flattened) on the dancer's skeleton `sk`. */
function poseCharacter(c, sk, P) {
  const at = (i, out) => out.set(P[3 * i], P[3 * i + 1], P[3 * i + 2]);
  const si = c.si;
  if (!c.srcLeg) c.srcLeg = c.legLenOf((r) => at(si[r], new THREE.Vector3()));
  at(si.l_upper_leg, _a); at(si.r_upper_leg, _b);
  _d.addVectors(_a, _b).multiplyScalar(0.5);
  at(si.chest, _now).sub(_d);
  const hips = frameQuat(_b.sub(_a), _now, _q2).multiply(c.restHipsInv); // rest frame -> the dancer's
  for (const b of c.plan) {
    _pw.copy(b.parentIsBone ? b.o.parent.userData.kWorld : b.parentWorld);
    const d = b.drive;
    if (d && d.hips) {
      b.world.copy(hips).multiply(b.restWorld);
    } else {
      b.world.copy(_pw).multiply(b.restLocal); // at rest under its parent now
      if (d) {
        // where the bone would point so, swung onto where the dancer's bone points
        _now.copy(d.restDir).applyQuaternion(_q.copy(b.world).multiply(b.restWorldInv));
        at(d.b, _src).sub(at(d.a, _x));
        if (_src.lengthSq() > 1e-12) b.world.premultiply(_q.setFromUnitVectors(_now, _src.normalize()));
      }
    }
    b.o.userData.kWorld = b.world;
    b.o.quaternion.copy(_pw.invert()).multiply(b.world);
  }
  // scaled to the dancer's leg length, the hips on the dancer's, the lowest foot on the dancer's lowest
  const s = c.srcLeg / c.legLen;
  c.height = s * c.restHeight;
  c.group.scale.setScalar(s);
  at(si.hips, c.group.position).addScaledVector(c.restHips, -s);
  c.group.updateMatrixWorld(true);
  let low = Infinity, lowSrc = Infinity;
  for (const r of ["l_foot", "r_foot", "l_toe", "r_toe"]) {
    low = Math.min(low, c.roles[r].getWorldPosition(_x).y);
    lowSrc = Math.min(lowSrc, P[3 * si[r] + 1]);
  }
  c.group.position.y += lowSrc - low;
  c.group.updateMatrixWorld(true);
}

function disposeCharacter(c) {
  c.group.traverse((o) => {
    if (o.geometry) o.geometry.dispose();
    if (o.material) { for (const k of Object.keys(o.material)) if (o.material[k] && o.material[k].isTexture) o.material[k].dispose(); o.material.dispose(); }
  });
}

/** Start loading skeleton `sk`'s character into view `v` (the file fetched once for all views). */
function loadCharacter(v, sk) {
  const url = sk.character.url;
  if (glbFetch.url !== url) {
    glbFetch = { url, promise: fetch(url).then((r) => { if (!r.ok) throw new Error(`${url}: HTTP ${r.status}`); return r.arrayBuffer(); }) };
  }
  api.character.url = url;
  api.character.status = "loading";
  glbFetch.promise.then((buf) => new GLTFLoader().parseAsync(buf, "")).then((gltf) => {
    if (v.skel !== sk) return; // another skeleton came meanwhile
    const c = buildCharacter(gltf, sk, COLOURS[v.key]);
    if (c.error) { setNote(c.error); return; }
    v.char = c;
    v.scene.add(c.group);
    v.frame = null; v.dirty = true; // posed and drawn on the next animation frame
    if (KEYS.every((k) => !api.views[k].skel || !api.views[k].skel.character || api.views[k].char)) api.character.status = "ready";
  }).catch((e) => setNote(`${sk.character.name}: ${e && e.message ? e.message : e}: the mannequin is shown`));
}

function setNote(text) {
  if (text) api.character.status = "mannequin";
  api.character.note = text;
  for (const k of KEYS) {
    const v = api.views[k];
    if (v) { v.note.textContent = text; v.note.style.display = text ? "" : "none"; }
  }
}

/** {role: [x, y, z]} world positions of the character's role joints in view `key` (metres, the
 * dancer's frame), and the roles whose bones it drives: for tests and tools. */
api.characterJoints = (key) => {
  const c = api.views[key] && api.views[key].char;
  if (!c) return null;
  const out = {};
  for (const [r, o] of Object.entries(c.roles)) out[r] = o.getWorldPosition(new THREE.Vector3()).toArray();
  return { joints: out, mapped: c.mapped, bones: c.bones.map((b) => b.quaternion.toArray()) };
};

// --------------------------------------------------------------------------- one view
function makeView(key) {
  const flat = document.getElementById(`cv-${key}`);
  const canvas = document.createElement("canvas");
  canvas.id = `gl-${key}`;
  canvas.className = "gl";
  flat.after(canvas); // under the column's label and weight bar, as the 2D canvas
  let empty = null;
  if (key !== "mix") { // the 2D figures' "NO CLIP", for a deck with nothing loaded
    empty = document.createElement("div");
    empty.className = "label";
    empty.textContent = "NO CLIP";
    empty.style.cssText = "top: 45%; font-size: 28px; font-weight: bold; color: #3a4254; display: none";
    canvas.after(empty);
  }
  const note = document.createElement("div"); // why the skinned character is not shown
  note.className = "label";
  note.style.cssText = "bottom: 8px; top: auto; font-size: 12px; color: #c9a04a; display: none";
  canvas.after(note);
  // a CPU rasteriser (SwiftShader, llvmpipe: a machine without a GPU) pays for every sample, so
  // there the views draw without multisampling at one pixel per CSS pixel
  const renderer = new THREE.WebGLRenderer({ canvas, antialias: !api.software, alpha: true });
  renderer.setPixelRatio(api.software ? 1 : Math.min(window.devicePixelRatio || 1, 2));
  renderer.outputColorSpace = THREE.SRGBColorSpace;

  const scene = new THREE.Scene();
  scene.add(new THREE.HemisphereLight(0xc8d8ff, 0x1a1c24, 1.4));
  const sun = new THREE.DirectionalLight(0xffffff, 2.2);
  sun.position.set(-1.5, 3, 2.5);
  scene.add(sun);
  const flashLight = new THREE.DirectionalLight(FLASH.beat, 0);
  flashLight.position.set(0, 2, 3);
  scene.add(flashLight);

  // the floor, in units of the character's height (scaled once the height is known)
  const floor = new THREE.Group();
  const disc = new THREE.Mesh(new THREE.CircleGeometry(3, 64),
    new THREE.MeshBasicMaterial({ color: 0x121722, transparent: true, opacity: 0.85 }));
  disc.rotation.x = -Math.PI / 2;
  floor.add(disc);
  const grid = new THREE.GridHelper(6, 24, 0x3a4560, 0x252c3c);
  grid.position.y = 0.001;
  floor.add(grid);
  scene.add(floor);
  const shadow = new THREE.Mesh(new THREE.CircleGeometry(0.18, 40),
    new THREE.MeshBasicMaterial({ color: 0x000000, transparent: true, opacity: 0.45, depthWrite: false }));
  shadow.rotation.x = -Math.PI / 2;
  shadow.position.y = 0.002;
  scene.add(shadow);
  const ring = new THREE.Mesh(new THREE.RingGeometry(0.26, 0.34, 64),
    new THREE.MeshBasicMaterial({ color: FLASH.beat, transparent: true, opacity: 0, depthWrite: false,
      blending: THREE.AdditiveBlending, side: THREE.DoubleSide }));
  ring.rotation.x = -Math.PI / 2;
  ring.position.y = 0.003;
  scene.add(ring);

  const camera = new THREE.PerspectiveCamera(FOV, 1, 0.01, 200);
  const controls = new OrbitControls(camera, canvas);
  controls.enablePan = false;
  controls.maxPolarAngle = Math.PI * 0.495; // never under the floor
  const v = {
    key, flat, canvas, empty, note, char: null, renderer, scene, camera, controls, floor, shadow, ring, flashLight,
    skel: null, man: null, frame: null, dirty: true, height: 0, follow: null, fitted: 0,
    seq: 0, renders: 0, ms: 0, w: 0, h: 0,
  };
  controls.addEventListener("change", () => { v.dirty = true; });
  canvas.addEventListener("dblclick", () => { v.fitted = 0; v.dirty = true; });
  canvas.addEventListener("webglcontextlost", (e) => { e.preventDefault(); fallBack(`WebGL context lost (${key})`); });
  return v;
}

/** Put the camera in front of the character (+Z), the whole figure in view. */
function fitCamera(v, h) {
  const t = Math.tan((FOV * Math.PI) / 360), aspect = v.w / Math.max(1, v.h);
  const dist = Math.max((1.25 * h) / (2 * t), (1.0 * h) / (2 * t * aspect));
  const cx = v.follow ? v.follow.x : 0, cz = v.follow ? v.follow.z : 0;
  // a little above the chest, looking slightly down, so the floor grid reads as a floor
  v.controls.target.set(cx, 0.48 * h, cz);
  v.camera.position.set(cx, 0.48 * h + 0.22 * dist, cz + 0.975 * dist);
  v.controls.minDistance = 0.4 * dist;
  v.controls.maxDistance = 4 * dist;
  v.controls.update();
  v.fitted = h;
}

function resize(v) {
  const w = v.canvas.clientWidth, h = v.canvas.clientHeight;
  if (w === v.w && h === v.h) return false;
  v.w = w; v.h = h;
  v.renderer.setSize(w, h, false);
  v.camera.aspect = w / Math.max(1, h);
  v.camera.updateProjectionMatrix();
  v.fitted = 0;
  return true;
}

/** Beat flash strength 0..1 and whether it is the downbeat: decays through each beat. */
function flash(beat) {
  if (beat === null || beat === undefined || !isFinite(beat)) return [0, false];
  const frac = beat - Math.floor(beat);
  const down = ((Math.floor(beat) % 4) + 4) % 4 === 0;
  return [(1 - frac) * (1 - frac) * (down ? 1 : 0.6), down];
}

// one height for all views, as the 2D figures: the tallest pose seen so far
const shared = { skel: null, height: 0 };

function update(v, f, sk) {
  const deck = v.key === "mix" ? null : (f.decks ? f.decks[v.key] : null);
  const pos = v.key === "mix" ? f.mix : deck ? deck.pos : null;
  if (sk !== v.skel) {
    if (v.man) { v.scene.remove(v.man.group); disposeMannequin(v.man); }
    if (v.char) { v.scene.remove(v.char.group); disposeCharacter(v.char); v.char = null; }
    v.man = sk ? buildMannequin(sk, COLOURS[v.key]) : null;
    if (v.man) v.scene.add(v.man.group);
    v.skel = sk; v.follow = null; v.fitted = 0;
    if (v.note.textContent) setNote("");
    if (sk && sk.character) {
      const why = characterProblem(sk);
      if (why) setNote(why); else loadCharacter(v, sk);
    }
  }
  const ok = v.man && pos && pos.length === 3 * sk.n;
  if (v.man) v.man.group.visible = !!ok && !v.char;
  if (v.char) v.char.group.visible = !!ok;
  v.shadow.visible = v.ring.visible = !!ok;
  if (v.empty) v.empty.style.display = ok ? "none" : "";
  if (!ok) {
    // an empty deck: its floor, seen as a character of the show's height would be
    const h = shared.height || 1.8;
    if (!v.fitted) { fitCamera(v, h); v.floor.scale.setScalar(h); }
    return;
  }
  const P = new Float32Array(pos.length);
  let ymax = -Infinity;
  for (let i = 0; i < pos.length; i++) { P[i] = pos[i] / 1000; if (i % 3 === 1) ymax = Math.max(ymax, P[i]); }
  if (shared.skel !== sk) { shared.skel = sk; shared.height = 0; }
  if (v.char) poseCharacter(v.char, sk, P);
  shared.height = Math.max(shared.height, ymax * 1.04, v.char ? v.char.height * 1.04 : 0, 1e-3);
  const h = shared.height;
  if (!v.char) poseMannequin(v.man, sk, P, h);

  // the camera follows the root over the floor (smoothly; a jump of a body height at once) and
  // keeps the orbit the performer dragged it to
  const root = { x: P[0], z: P[2] };
  if (!v.follow) v.follow = { ...root };
  const dx = root.x - v.follow.x, dz = root.z - v.follow.z;
  const far = Math.hypot(dx, dz) > h, k = far ? 1 : 0.08;
  v.follow.x += k * dx; v.follow.z += k * dz;
  if (!v.fitted || Math.abs(v.fitted - h) > 0.05 * h) fitCamera(v, h);
  else {
    _d.set(v.follow.x - v.controls.target.x, 0, v.follow.z - v.controls.target.z);
    v.controls.target.add(_d); v.camera.position.add(_d);
  }
  v.floor.scale.setScalar(h);
  v.floor.position.set(Math.round(v.follow.x / (h / 4)) * (h / 4), 0, Math.round(v.follow.z / (h / 4)) * (h / 4));
  v.shadow.scale.setScalar(h);
  v.shadow.position.set(P[0], 0.002, P[2]);
  v.ring.scale.setScalar(h);
  v.ring.position.set(P[0], 0.003, P[2]);

  const beat = v.key === "mix" ? (f.master ? f.master.beat : null) : deck && deck.playing ? deck.beat : null;
  const [s, down] = flash(beat);
  const c = down ? FLASH.down : FLASH.beat;
  v.ring.material.color.setHex(c);
  v.ring.material.opacity = s;
  v.flashLight.color.setHex(c);
  v.flashLight.intensity = 1.6 * s;
}

// --------------------------------------------------------------------------- the loop
function loop() {
  if (!api.active) return;
  requestAnimationFrame(loop);
  const view = window.kaguraView;
  const S = view ? view.state : null;
  const f = S ? S.frame : null, sk = S ? S.skel : null;
  for (const key of KEYS) {
    const v = api.views[key];
    if (!v.canvas.clientWidth || !v.canvas.clientHeight) continue; // hidden (audience view)
    if (resize(v)) v.dirty = true;
    const fresh = f && f !== v.frame;
    if (!fresh && !v.dirty) continue;
    const t0 = performance.now();
    if (f && (fresh || !v.fitted)) update(v, f, sk);
    v.renderer.render(v.scene, v.camera);
    v.frame = f; v.dirty = false;
    v.seq = f ? f.seq : 0;
    v.renders++;
    v.ms = 0.9 * v.ms + 0.1 * (performance.now() - t0);
    api.stats.rendered++;
  }
  api.stats.renderMs = KEYS.reduce((a, k) => a + api.views[k].ms, 0);
}

function showFlat(flat) {
  for (const key of KEYS) {
    const v = api.views[key];
    if (v) v.canvas.style.display = flat ? "none" : "";
    if (v && v.empty && flat) v.empty.style.display = "none";
    const cv = document.getElementById(`cv-${key}`);
    if (cv) cv.style.display = flat ? "" : "none";
  }
}

function fallBack(reason) {
  api.active = false;
  api.reason = reason;
  showFlat(true);
  const S = window.kaguraView && window.kaguraView.state;
  if (S) S.dirty = true; // view.js redraws the 2D figures on its next frame
}

function start() {
  if (new URLSearchParams(location.search).get("stage") === "2d") { api.reason = "?stage=2d"; return; }
  const gl = webGL2Renderer();
  if (gl === null) { api.reason = "no WebGL2"; return; }
  api.renderer = gl;
  api.software = /swiftshader|llvmpipe|softpipe|software/i.test(gl);
  try {
    for (const key of KEYS) api.views[key] = makeView(key);
  } catch (e) {
    for (const key of KEYS) {
      const v = api.views[key];
      if (v) { v.renderer.dispose(); v.canvas.remove(); }
    }
    api.views = {};
    api.reason = `WebGL failed: ${e && e.message ? e.message : e}`;
    return;
  }
  api.active = true;
  api.reason = "";
  showFlat(false);
  requestAnimationFrame(loop);
}

start();
