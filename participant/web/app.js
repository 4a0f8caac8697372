// The participant page: the city through the live T_VP, the dog, the goal, the boundary
// during a reset; in WebXR the headset's poses go back to the controller (docs/xr.md).
//
// Frames. P is the room, V the city (both metres, z up, docs/xr.md). three.js is y up:
// the scene's root maps P to three's world, root = C * K^-1, where C rotates z up to y up
// ((x, y, z) -> (x, z, -y)) and K is the calibration: the pose in P of the XR floor space
// (identity: the XR origin is P's origin and XR's -z is P's +y). Inside root, `world` is
// T_PV = T_VP^-1, so the city, the dog and the goal are drawn in V coordinates.
import * as THREE from "three";
import { GLTFLoader } from "three/addons/loaders/GLTFLoader.js";

const params = new URLSearchParams(location.search);
// The user this page is: "/u2/" or "?user=u2"; "/" is the controller's first user.
const pathUser = location.pathname.split("/").filter(Boolean)[0];
const USER = params.get("user") || (pathUser && pathUser !== "index.html" ? pathUser : null);
let user = USER || "u1"; // the controller's answer (hello.user) wins
const EMULATE = params.get("emulate"); // "quest3": an emulated headset (IWER), for tests and demos

const statusEl = document.getElementById("status");
const enterBtn = document.getElementById("enter-vr");
const recenterBtn = document.getElementById("recenter");

// --- state shown to tests and benchmarks ---------------------------------------------
const ahg = {
  user,
  ready: false, // city loaded and a first frame applied
  hello: null,
  frame: null,
  frames: 0, // frames received
  rendered: 0,
  xr: false,
  posesSent: 0,
  clockOffsetS: null,
  rttS: null,
  clockSource: null, // "worker" or "page": whose round trip the offset came from
  workerSyncs: 0,
  frameIntervalsMs: [],
  renderMs: [],
  errors: [],
  saved: null,
};
window.ahg = ahg;

// --- renderer, scene, camera ------------------------------------------------------------
const renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio, 2));
renderer.setSize(window.innerWidth, window.innerHeight);
renderer.xr.enabled = true;
renderer.xr.setReferenceSpaceType("local-floor");
document.body.prepend(renderer.domElement);

const scene = new THREE.Scene();
ahg.scene = scene;
scene.background = new THREE.Color(0x9cc3e6);
scene.fog = new THREE.Fog(0x9cc3e6, 60, 220);

const camera = new THREE.PerspectiveCamera(70, window.innerWidth / window.innerHeight, 0.05, 500);
camera.matrixAutoUpdate = false;
scene.add(camera);

const root = new THREE.Group(); // P
root.matrixAutoUpdate = false;
scene.add(root);
const world = new THREE.Group(); // V, placed in P by T_PV
world.matrixAutoUpdate = false;
root.add(world);
// The light belongs to the city (frame V): redirection turns the city, its shading with it.
{
  const sky = new THREE.HemisphereLight(0xeef4ff, 0x445544, 2.2);
  sky.position.set(0, 0, 1); // z is up in V
  const sun = new THREE.DirectionalLight(0xffffff, 1.6);
  sun.position.set(40, -20, 80);
  world.add(sky, sun, sun.target);
}

const C = new THREE.Matrix4().makeRotationX(-Math.PI / 2); // P (z up) -> three (y up)
const C_inv = C.clone().invert();
// Camera axes in the body frame (body +x forward, +z up): camera -z = body +x, +y = body +z.
const B = new THREE.Matrix4().set(0, 0, -1, 0, -1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1);
const B_inv = B.clone().invert();

function pose2(x, y, yaw) {
  return new THREE.Matrix4().makeRotationZ(yaw).setPosition(x, y, 0);
}
function yawOf(m) {
  // heading of the body's +x axis projected on the floor
  const e = m.elements;
  return Math.atan2(e[1], e[0]);
}

// --- calibration K (XR floor space in P) ---------------------------------------------------
function loadK() {
  const fromUrl = params.get("origin"); // "x,y,yaw_deg"
  const text = fromUrl || localStorage.getItem(`ahg.xr.origin.${user}`);
  if (text) {
    const [x, y, d] = text.split(",").map(Number);
    if ([x, y, d].every(Number.isFinite)) return pose2(x, y, (d * Math.PI) / 180);
  }
  return new THREE.Matrix4();
}
let K = loadK();

// --- static content: boundary, goal, dog --------------------------------------------------
const boundary = new THREE.Group();
boundary.name = "boundary";
boundary.visible = false;
root.add(boundary);
const obstaclesP = new THREE.Group();
root.add(obstaclesP);

function gridTexture() {
  const canvas = document.createElement("canvas");
  canvas.width = canvas.height = 64;
  const g = canvas.getContext("2d");
  g.fillStyle = "rgba(255,120,40,0.25)";
  g.fillRect(0, 0, 64, 64);
  g.strokeStyle = "rgba(255,90,20,0.95)";
  g.lineWidth = 4;
  g.strokeRect(0, 0, 64, 64);
  const tex = new THREE.CanvasTexture(canvas);
  tex.wrapS = tex.wrapT = THREE.RepeatWrapping;
  return tex;
}

function buildBoundary(room) {
  // The room's walls as a translucent grid fence, 2.4 m high (shown during resets:
  // the paper's control condition shows the boundary when a reset is due).
  const pts = room.boundary;
  const height = 2.4;
  for (let i = 0; i < pts.length; i++) {
    const [x0, y0] = pts[i];
    const [x1, y1] = pts[(i + 1) % pts.length];
    const len = Math.hypot(x1 - x0, y1 - y0);
    const tex = gridTexture();
    tex.repeat.set(len / 0.5, height / 0.5);
    const wall = new THREE.Mesh(
      new THREE.PlaneGeometry(len, height),
      new THREE.MeshBasicMaterial({ map: tex, transparent: true, side: THREE.DoubleSide, depthWrite: false }),
    );
    wall.position.set((x0 + x1) / 2, (y0 + y1) / 2, height / 2);
    wall.rotation.set(Math.PI / 2, 0, Math.atan2(y1 - y0, x1 - x0), "ZXY");
    boundary.add(wall);
  }
}

function buildGoal(task) {
  const group = new THREE.Group();
  const r = task.goal_radius_m;
  const beam = new THREE.Mesh(
    new THREE.CylinderGeometry(r * 0.35, r * 0.35, 30, 24, 1, true),
    new THREE.MeshBasicMaterial({ color: 0x33ff88, transparent: true, opacity: 0.35, side: THREE.DoubleSide, depthWrite: false }),
  );
  beam.rotation.x = Math.PI / 2; // cylinder axis y -> z
  beam.position.z = 15;
  const ring = new THREE.Mesh(
    new THREE.RingGeometry(r * 0.8, r, 48),
    new THREE.MeshBasicMaterial({ color: 0x22dd66, side: THREE.DoubleSide }),
  );
  ring.position.z = 0.2;
  group.add(beam, ring);
  group.position.set(task.goal[0], task.goal[1], 0);
  group.name = "goal";
  world.add(group);
  return group;
}

function buildDog(name = "dog", furColor = 0xb07a3c, parent = world) {
  // A procedural dog, forward +x, up +z, about 0.5 m tall; legs swing with the distance walked.
  const dog = new THREE.Group();
  dog.name = name;
  const fur = new THREE.MeshStandardMaterial({ color: furColor, roughness: 0.9 });
  const dark = new THREE.MeshStandardMaterial({ color: 0x3a2a1a, roughness: 0.9 });
  const body = new THREE.Mesh(new THREE.BoxGeometry(0.6, 0.26, 0.26), fur);
  body.position.z = 0.42;
  const head = new THREE.Mesh(new THREE.BoxGeometry(0.24, 0.2, 0.22), fur);
  head.position.set(0.38, 0, 0.6);
  const snout = new THREE.Mesh(new THREE.BoxGeometry(0.12, 0.12, 0.1), dark);
  snout.position.set(0.54, 0, 0.56);
  const tail = new THREE.Mesh(new THREE.BoxGeometry(0.22, 0.05, 0.05), fur);
  tail.position.set(-0.38, 0, 0.55);
  tail.rotation.y = -0.6;
  dog.add(body, head, snout, tail);
  const legs = [];
  for (const [lx, ly] of [[0.22, 0.09], [0.22, -0.09], [-0.22, 0.09], [-0.22, -0.09]]) {
    const hip = new THREE.Group();
    hip.position.set(lx, ly, 0.34);
    const leg = new THREE.Mesh(new THREE.BoxGeometry(0.07, 0.07, 0.34), dark);
    leg.position.z = -0.17;
    hip.add(leg);
    dog.add(hip);
    legs.push(hip);
  }
  dog.userData = { legs, tail, phase: 0, lastX: null, lastY: null };
  dog.visible = false;
  parent.add(dog);
  return dog;
}
const dog = buildDog();

function animateDog(d, dtS) {
  if (!d || !d.present) {
    dog.visible = false;
    return;
  }
  placeDog(dog, d.position, d.yaw_rad, Math.abs(d.speed_mps || 0), dtS);
}

function placeDog(dog, position, yawRad, speed, dtS) {
  const u = dog.userData;
  dog.visible = true;
  dog.position.set(position[0], position[1], 0);
  dog.rotation.set(0, 0, yawRad);
  // Walk cycle: one stride (two steps) per 0.6 m walked, swing amplitude with speed.
  u.phase += (2 * Math.PI * speed * dtS) / 0.6;
  const amp = Math.min(0.6, speed * 0.5);
  u.legs.forEach((hip, i) => {
    const sign = i === 0 || i === 3 ? 1 : -1;
    hip.rotation.y = sign * amp * Math.sin(u.phase);
  });
  u.tail.rotation.z = 0.4 * Math.sin(u.phase * 2 + (speed < 0.05 ? performance.now() / 150 : 0));
}

// --- the other users of a shared room (vr/others, docs/xr.md "Several users") --------------
// Each other user as an avatar and their robot as their dog, drawn where the body is in the
// room (the controller maps it through this user's own T_VP: the bodies are in V already).
// One colour per user in the controller's user order, as the console draws them.
const USER_COLORS = [0x4678f0, 0x28aa5a, 0xbe46c8, 0xe6961e];
const others = new THREE.Group();
others.name = "others";
world.add(others);
const otherBodies = new Map(); // "avatar-u2" / "dog-u2" -> Object3D

function userColor(id) {
  const users = (ahg.hello && ahg.hello.users) || [];
  const k = Math.max(0, users.indexOf(id));
  return USER_COLORS[k % USER_COLORS.length];
}

function labelSprite(text, color) {
  const canvas = document.createElement("canvas");
  canvas.width = 256;
  canvas.height = 64;
  const g = canvas.getContext("2d");
  g.fillStyle = "rgba(20, 24, 30, 0.75)";
  g.fillRect(0, 0, 256, 64);
  g.fillStyle = `#${color.toString(16).padStart(6, "0")}`;
  g.font = "bold 40px system-ui, sans-serif";
  g.textAlign = "center";
  g.textBaseline = "middle";
  g.fillText(text, 128, 32, 240);
  const sprite = new THREE.Sprite(
    new THREE.SpriteMaterial({ map: new THREE.CanvasTexture(canvas), depthWrite: false }),
  );
  sprite.scale.set(0.6, 0.15, 1);
  return sprite;
}

function buildAvatar(id) {
  // A simple figure, forward +x, up +z, 1.75 m: body, head, a nose for the heading, a label.
  const color = userColor(id);
  const avatar = new THREE.Group();
  avatar.name = `avatar-${id}`;
  const mat = new THREE.MeshStandardMaterial({ color, roughness: 0.7 });
  const body = new THREE.Mesh(new THREE.CylinderGeometry(0.18, 0.22, 1.35, 16), mat);
  body.rotation.x = Math.PI / 2; // cylinder axis y -> z
  body.position.z = 0.68;
  const head = new THREE.Mesh(new THREE.SphereGeometry(0.13, 16, 12), mat);
  head.position.z = 1.58;
  const nose = new THREE.Mesh(
    new THREE.BoxGeometry(0.1, 0.05, 0.05),
    new THREE.MeshStandardMaterial({ color: 0x202020 }),
  );
  nose.position.set(0.14, 0, 1.58);
  const label = labelSprite(id, color);
  label.position.z = 1.95;
  avatar.add(body, head, nose, label);
  others.add(avatar);
  return avatar;
}

function otherBody(kind, id) {
  const key = `${kind}-${id}`;
  let body = otherBodies.get(key);
  if (!body) {
    if (kind === "avatar") {
      body = buildAvatar(id);
    } else {
      // The dog model, its fur tinted with the user's colour.
      const fur = new THREE.Color(0xb07a3c).lerp(new THREE.Color(userColor(id)), 0.6);
      body = buildDog(key, fur.getHex(), others);
      const label = labelSprite(`${id}'s dog`, userColor(id));
      label.position.z = 0.95;
      body.add(label);
    }
    otherBodies.set(key, body);
  }
  return body;
}

function drawOthers(o, dtS) {
  const seen = new Set();
  for (const b of (o && o.bodies) || []) {
    const body = otherBody(b.kind, b.user);
    seen.add(body);
    const speed = Math.hypot(b.velocity_mps[0], b.velocity_mps[1]);
    if (b.kind === "dog") {
      placeDog(body, b.position, b.yaw_rad, speed, dtS);
    } else {
      body.visible = true;
      body.position.set(b.position[0], b.position[1], 0);
      body.rotation.set(0, 0, b.yaw_rad);
    }
  }
  for (const body of otherBodies.values()) if (!seen.has(body)) body.visible = false;
}

// Turn prompt during a reset: an arrow in front of the eyes, pointing the way to turn.
const arrow = new THREE.Group();
arrow.name = "turn-arrow";
{
  const mat = new THREE.MeshBasicMaterial({ color: 0xff7a1a, depthTest: false });
  const shaft = new THREE.Mesh(new THREE.BoxGeometry(0.28, 0.05, 0.01), mat);
  const headShape = new THREE.Shape();
  headShape.moveTo(0, 0.09);
  headShape.lineTo(0.12, 0);
  headShape.lineTo(0, -0.09);
  const head = new THREE.Mesh(new THREE.ShapeGeometry(headShape), mat);
  head.position.x = 0.14;
  arrow.add(shaft, head);
  arrow.position.set(0, -0.05, -1.0);
  arrow.renderOrder = 10;
  arrow.visible = false;
  camera.add(arrow);
}

// A notice in front of the eyes (also in VR, where the page's text is not seen): e-stop,
// lost tracking, lost connection, a finished session.
const notice = new THREE.Mesh(
  new THREE.PlaneGeometry(0.8, 0.2),
  new THREE.MeshBasicMaterial({ transparent: true, depthTest: false }),
);
notice.name = "notice";
notice.position.set(0, 0.22, -1.0);
notice.renderOrder = 11;
notice.visible = false;
camera.add(notice);
{
  const canvas = document.createElement("canvas");
  canvas.width = 1024;
  canvas.height = 256;
  notice.userData = { canvas, text: "" };
  notice.material.map = new THREE.CanvasTexture(canvas);
}
function setNotice(text) {
  ahg.notice = text;
  notice.visible = !!text;
  if (!text || notice.userData.text === text) return;
  notice.userData.text = text;
  const g = notice.userData.canvas.getContext("2d");
  g.clearRect(0, 0, 1024, 256);
  g.fillStyle = "rgba(20, 24, 30, 0.8)";
  g.fillRect(0, 0, 1024, 256);
  g.fillStyle = "#ffd24a";
  g.font = "bold 64px system-ui, sans-serif";
  g.textAlign = "center";
  g.textBaseline = "middle";
  g.fillText(text, 512, 128, 980);
  notice.material.map.needsUpdate = true;
}
ahg.notice = "";

// --- the city ---------------------------------------------------------------------------------
let cityLoaded = false;
function loadCity(city) {
  if (!city) {
    cityLoaded = true;
    return;
  }
  new GLTFLoader().load(
    city.url,
    (gltf) => {
      const model = gltf.scene; // exported by the controller in V, z up
      model.traverse((o) => {
        if (o.isMesh && o.material) {
          const m = o.material;
          o.material = new THREE.MeshLambertMaterial({
            color: m.color || 0xffffff,
            vertexColors: !!o.geometry.attributes.color,
            side: THREE.DoubleSide,
          });
        }
      });
      model.name = "city";
      world.add(model);
      cityLoaded = true;
      ahg.ready = ahg.frames > 0;
    },
    undefined,
    (err) => {
      ahg.errors.push(`city: ${err}`);
      cityLoaded = true;
    },
  );
}

// --- WebSocket to the controller ------------------------------------------------------------
const nowS = () => (performance.timeOrigin + performance.now()) / 1000;
const controllerNowS = () => nowS() + (ahg.clockOffsetS || 0);
let ws = null;
let lastFrameAt = null;
let wasRunning = false;
let wasEnded = false;

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const who = USER ? `?user=${encodeURIComponent(USER)}` : "";
  ws = new WebSocket(`${scheme}://${location.host}/ws${who}`);
  ws.onopen = () => sync();
  ws.onmessage = (ev) => onMessage(JSON.parse(ev.data));
  ws.onclose = (ev) => {
    setNotice("No connection to the controller");
    setStatus(`Disconnected from the controller${ev.reason ? `: ${ev.reason}` : ""}; retrying...`);
    setTimeout(connect, 1000);
  };
}

// The controller's clock: the offset of the sync round trip with the smallest delay
// (NTP's rule; one up to 1.5x it is taken too, so a drifting clock is followed). The
// clock worker's round trips (clock-worker.js, a thread and a connection of its own) do
// not wait for this thread's render loop, so they win; the page's own syncs below are
// the fallback where a worker cannot run.
function acceptSync(c, s, t1, source) {
  const rtt = t1 - c;
  if (ahg.rttS === null || rtt <= ahg.rttS * 1.5) {
    ahg.rttS = ahg.rttS === null ? rtt : Math.min(ahg.rttS, rtt);
    ahg.clockOffsetS = s - (c + t1) / 2;
    ahg.clockSource = source;
  }
}

function startClockWorker() {
  if (typeof Worker === "undefined") return;
  try {
    const worker = new Worker(new URL("clock-worker.js", location.href));
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    worker.onmessage = (ev) => {
      ahg.workerSyncs += 1;
      acceptSync(ev.data.c, ev.data.s, ev.data.t1, "worker");
    };
    worker.onerror = (e) => ahg.errors.push(`clock worker: ${e.message || e}`);
    worker.postMessage({ url: `${scheme}://${location.host}/clock` });
    ahg.clockWorker = worker;
  } catch (e) {
    ahg.errors.push(`clock worker: ${e}`);
  }
}

let syncTimer = null;
function sync() {
  if (ws && ws.readyState === WebSocket.OPEN) ws.send(JSON.stringify({ type: "sync", c: nowS() }));
  clearTimeout(syncTimer);
  syncTimer = setTimeout(sync, ahg.clockOffsetS === null ? 200 : 5000);
}

function onMessage(msg) {
  if (msg.type === "hello") {
    if (!ahg.hello) {
      ahg.hello = msg;
      if (msg.user && msg.user !== user) {
        user = ahg.user = msg.user;
        K = loadK(); // the calibration is kept per user
      }
      buildBoundary(msg.room);
      if (msg.task) buildGoal(msg.task);
      loadCity(msg.city);
      buildForm(msg.questionnaire);
      recenterBtn.hidden = msg.tracking !== "xr";
    }
  } else if (msg.type === "frame") {
    onFrame(msg);
  } else if (msg.type === "sync") {
    acceptSync(msg.c, msg.s, nowS(), "page");
  } else if (msg.type === "saved") {
    onSaved(msg);
  } else if (msg.type === "error") {
    ahg.errors.push(msg.problem);
    console.warn("controller refused:", msg.problem);
  }
}

const T_PV = new THREE.Matrix4();
function onFrame(f) {
  const t = performance.now();
  const dtS = lastFrameAt === null ? 0 : (t - lastFrameAt) / 1000;
  lastFrameAt = t;
  ahg.frame = f;
  ahg.frames += 1;
  const r = f.redirection;
  if (r) {
    const m = r.matrix; // row-major T_VP (P -> V)
    T_PV.set(...m[0], ...m[1], ...m[2], ...m[3]).invert();
    world.matrix.copy(T_PV);
    world.matrixWorldNeedsUpdate = true;
    boundary.visible = !!r.reset;
    arrow.visible = !!r.reset;
    if (r.reset) arrow.rotation.z = r.reset.direction > 0 ? Math.PI : 0; // +1: turn left
  }
  animateDog(f.dog, dtS);
  drawOthers(f.others, dtS);
  const s = f.session;
  if (wasRunning && !s.running) endOfSession();
  if (s.running) wasEnded = false;
  wasRunning = s.running;
  if (cityLoaded) ahg.ready = true;
  setStatus(statusText(f));
  setNotice(
    f.estop ? "E-STOP: please stand still"
      : !f.tracking_ok && s.running ? "Tracking lost: please stand still"
      : wasEnded ? "Session finished" : "",
  );
}

function statusText(f) {
  const h = ahg.hello || {};
  const s = f.session;
  const lines = [
    `${h.room ? h.room.name : ""} · ${h.city ? h.city.name : "no city"} · user ${user} · tracking ${h.tracking}`,
    s.running ? `Session ${s.number}: ${s.participant}, ${s.condition}, ${s.elapsed_s.toFixed(0)} s` : "No session running",
  ];
  if (f.estop) lines.push("E-STOP");
  if (!f.tracking_ok) lines.push("Tracking lost: the robot is stopped");
  if (f.redirection && f.redirection.reset) lines.push("Reset: turn " + (f.redirection.reset.direction > 0 ? "left" : "right"));
  return lines.join("\n");
}
function setStatus(text) {
  statusEl.textContent = text;
}

// --- the view ---------------------------------------------------------------------------------
const tmp = new THREE.Matrix4();
function placeDesktopCamera() {
  // First-person view of the user the controller sees (the simulated participant in the demo).
  const f = ahg.frame;
  const h = ahg.hello;
  const eye = h ? h.eye_height_m : 1.6;
  let x = 0, y = 0, yaw = 0;
  if (f && f.hmd) {
    x = f.hmd.position[0];
    y = f.hmd.position[1];
    const [w, , , z] = f.hmd.wxyz;
    yaw = 2 * Math.atan2(z, w);
  } else if (h) {
    [x, y] = h.room.center;
  }
  root.matrix.copy(C);
  root.matrixWorldNeedsUpdate = true;
  // camera (in three's world) = C * H_P * B
  tmp.copy(pose2(x, y, yaw)).setPosition(x, y, eye);
  camera.matrix.copy(C).multiply(tmp).multiply(B);
  camera.matrixWorldNeedsUpdate = true;
}

function placeXrRoot() {
  const h = ahg.hello;
  const f = ahg.frame;
  if (h && h.tracking !== "xr" && f && f.hmd) {
    // Simulated participant: ride along, the XR floor origin at their feet, facing their way.
    const [w, , , z] = f.hmd.wxyz;
    K = pose2(f.hmd.position[0], f.hmd.position[1], 2 * Math.atan2(z, w) - Math.PI / 2);
  }
  root.matrix.copy(C).multiply(tmp.copy(K).invert());
  root.matrixWorldNeedsUpdate = true;
}

// The headset's pose in P with the body convention of tracking/hmd (+x forward, z up).
const headP = new THREE.Matrix4();
const q = new THREE.Quaternion();
const pos = new THREE.Vector3();
const scl = new THREE.Vector3();
function poseInP(xrMatrix) {
  headP.copy(K).multiply(C_inv).multiply(xrMatrix);
  const m = headP.multiply(B_inv);
  m.decompose(pos, q, scl);
  return {
    t: controllerNowS(),
    position: [pos.x, pos.y, pos.z],
    wxyz: [q.w, q.x, q.y, q.z],
  };
}

const xrM = new THREE.Matrix4();
function sendXrPoses(xrFrame) {
  if (!ws || ws.readyState !== WebSocket.OPEN || ahg.clockOffsetS === null) return;
  const space = renderer.xr.getReferenceSpace();
  const viewer = xrFrame.getViewerPose(space);
  if (!viewer) return;
  const poses = { hmd: poseInP(xrM.fromArray(viewer.transform.matrix)) };
  for (const source of xrFrame.session.inputSources) {
    if (!source.gripSpace || (source.handedness !== "left" && source.handedness !== "right")) continue;
    const grip = xrFrame.getPose(source.gripSpace, space);
    if (grip) poses[source.handedness] = poseInP(xrM.fromArray(grip.transform.matrix));
  }
  ws.send(JSON.stringify({ type: "pose", poses }));
  ahg.posesSent += 1;
  ahg.lastPose = poses;
}

let lastRenderAt = null;
function animate(time, xrFrame) {
  const t0 = performance.now();
  if (lastRenderAt !== null) {
    ahg.frameIntervalsMs.push(t0 - lastRenderAt);
    if (ahg.frameIntervalsMs.length > 2000) ahg.frameIntervalsMs.splice(0, 1000);
  }
  lastRenderAt = t0;
  if (xrFrame) {
    sendXrPoses(xrFrame);
    placeXrRoot();
  } else {
    placeDesktopCamera();
  }
  renderer.render(scene, camera);
  ahg.rendered += 1;
  ahg.renderMs.push(performance.now() - t0);
  if (ahg.renderMs.length > 2000) ahg.renderMs.splice(0, 1000);
}
renderer.setAnimationLoop(animate);

window.addEventListener("resize", () => {
  camera.aspect = window.innerWidth / window.innerHeight;
  camera.updateProjectionMatrix();
  renderer.setSize(window.innerWidth, window.innerHeight);
});

// The camera's pose in V (for tests): where the participant's eyes are in the city.
ahg.viewInV = () => {
  const cam = new THREE.Matrix4().copy(renderer.xr.isPresenting ? renderer.xr.getCamera().matrixWorld : camera.matrixWorld);
  const inV = new THREE.Matrix4().copy(world.matrixWorld).invert().multiply(cam).multiply(B_inv);
  inV.decompose(pos, q, scl);
  return { x: pos.x, y: pos.y, z: pos.z, yaw_rad: yawOf(inV) };
};

// --- WebXR ----------------------------------------------------------------------------------
async function setupXr() {
  if (EMULATE) {
    const iwer = await import("./vendor/iwer/iwer.module.min.js");
    const configs = { quest3: iwer.metaQuest3, quest2: iwer.metaQuest2, questpro: iwer.metaQuestPro };
    const device = new iwer.XRDevice(configs[EMULATE] || iwer.metaQuest3);
    device.installRuntime({ forceInstall: true });
    ahg.emulatedDevice = device;
  }
  if (!navigator.xr) return;
  let supported = false;
  try {
    supported = await navigator.xr.isSessionSupported("immersive-vr");
  } catch (e) {
    ahg.errors.push(`xr: ${e}`);
  }
  if (!supported) return;
  enterBtn.hidden = false;
  enterBtn.onclick = () => (renderer.xr.isPresenting ? renderer.xr.getSession().end() : enterVr());
}

async function enterVr() {
  const session = await navigator.xr.requestSession("immersive-vr", {
    optionalFeatures: ["local-floor", "bounded-floor"],
  });
  await renderer.xr.setSession(session);
  ahg.xr = true;
  enterBtn.textContent = "Exit VR";
  session.addEventListener("end", () => {
    ahg.xr = false;
    enterBtn.textContent = "Enter VR";
  });
  // Squeeze (grip) on a controller recenters, in live tracking only.
  session.addEventListener("squeeze", () => recenter());
}
ahg.enterVr = enterVr;

function recenter() {
  // Stand at the room's centre facing P's +x: from now on that pose is (centre, yaw 0).
  const h = ahg.hello;
  if (!h || h.tracking !== "xr" || !ahg.lastPose) return;
  const p = ahg.lastPose.hmd; // in P under the current K
  const [w, , , z] = p.wxyz;
  const measured = pose2(p.position[0], p.position[1], 2 * Math.atan2(z, w));
  const target = pose2(h.room.center[0], h.room.center[1], 0);
  K = target.multiply(measured.invert()).multiply(K);
  const e = K.elements;
  const text = [e[12], e[13], (Math.atan2(e[1], e[0]) * 180) / Math.PI].map((v) => v.toFixed(4)).join(",");
  localStorage.setItem(`ahg.xr.origin.${user}`, text);
}
recenterBtn.onclick = recenter;

// --- the questionnaire ---------------------------------------------------------------------
const form = document.getElementById("form");
const formItems = document.getElementById("form-items");
const formResult = document.getElementById("form-result");
let formSpec = null;

function ratingRow(name, label, lo, hi) {
  const row = document.createElement("div");
  row.className = "item";
  const text = document.createElement("span");
  text.textContent = label;
  row.append(text);
  for (let v = lo; v <= hi; v++) {
    const l = document.createElement("label");
    l.className = "r";
    const input = document.createElement("input");
    input.type = "radio";
    input.name = name;
    input.value = String(v);
    l.append(input, document.createTextNode(String(v)));
    row.append(l);
  }
  return row;
}

function buildForm(spec) {
  // The same items, ranges and storage as the console's Questionnaire panel.
  formSpec = spec;
  const [plo, phi] = spec.presence_range;
  const [slo, shi] = spec.ssq_range;
  const sections = [
    ["presence", `Presence (${plo} low - ${phi} high)`, Array.from({ length: spec.presence_items }, (_, i) => `Presence item ${i + 1}`), plo, phi],
    ["ssq_post", `Simulator sickness now (${slo} none - ${shi} severe)`, spec.ssq_items, slo, shi],
    ["ssq_pre", `Simulator sickness before the session (${slo} none - ${shi} severe)`, spec.ssq_items, slo, shi],
  ];
  for (const [kind, title, labels, lo, hi] of sections) {
    const fs = document.createElement("fieldset");
    fs.dataset.kind = kind;
    const legend = document.createElement("legend");
    legend.textContent = title;
    fs.append(legend);
    labels.forEach((label, i) => fs.append(ratingRow(`${kind}-${i}`, label, lo, hi)));
    formItems.append(fs);
  }
}

function openForm() {
  form.hidden = false;
  formResult.textContent = "";
  const f = ahg.frame;
  document.getElementById("form-target").textContent = formSpec && !formSpec.stored
    ? "This controller is not recording sessions: answers cannot be stored."
    : f && f.session.participant ? `Participant ${f.session.participant}` : "";
}
document.getElementById("open-form").onclick = openForm;
document.getElementById("form-close").onclick = () => (form.hidden = true);
ahg.openForm = openForm;

function endOfSession() {
  wasEnded = true;
  if (renderer.xr.isPresenting) renderer.xr.getSession().end();
  openForm();
}

form.addEventListener("submit", (ev) => {
  ev.preventDefault();
  const message = { type: "questionnaire" };
  for (const fs of formItems.querySelectorAll("fieldset")) {
    const kind = fs.dataset.kind;
    const n = kind === "presence" ? formSpec.presence_items : formSpec.ssq_items.length;
    const values = [];
    for (let i = 0; i < n; i++) {
      const checked = form.querySelector(`input[name="${kind}-${i}"]:checked`);
      values.push(checked ? Number(checked.value) : null);
    }
    const answered = values.filter((v) => v !== null).length;
    if (answered === 0) continue;
    if (answered < n) {
      formResult.textContent = `${fs.querySelector("legend").textContent}: answer all ${n} items or none`;
      return;
    }
    message[kind] = values;
  }
  if (Object.keys(message).length === 1) {
    formResult.textContent = "Nothing answered yet";
    return;
  }
  ws.send(JSON.stringify(message));
  formResult.textContent = "Saving...";
});

function onSaved(msg) {
  ahg.saved = msg;
  formResult.textContent = msg.ok ? `Saved (${msg.kinds.join(", ")}) in ${msg.file}. Thank you!` : `Not saved: ${msg.reason}`;
  if (msg.ok) form.reset();
}

// --- start --------------------------------------------------------------------------------
startClockWorker();
connect();
setupXr().catch((e) => ahg.errors.push(`xr setup: ${e}`));
