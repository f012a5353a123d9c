// graspmatch viewer page: the ranked grasps of one `graspmatch synthesize --out` folder.
//
// Reads exactly the files synthesize wrote: grasps.json and the grasp_NN.glb files (object node
// `object`, hand nodes `hand_*`, achieved-contact spheres `contact_*`; object frame, metres), plus
// `_viewer/region.json` (the region's selected faces, computed by graspmatch.region in Python).
// Served: they are fetched from the folder.  Exported: they are embedded as base64 in
// window.__GRASPMATCH_EMBED__ = {files: {name: base64}} and nothing is fetched.
//
// The page says it has rendered through window.__graspmatchReady = true and
// <body data-ready="true">; <body data-shown="RANK"> names the grasp on screen once painted.

import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';

const EMBED = window.__GRASPMATCH_EMBED__ || null;
const GRASPS_JSON = 'grasps.json';
const REGION_JSON = '_viewer/region.json';

const BACKGROUND = 0xeef0f3;
const REGION_COLOR = 0x35b56a;
const MISSED_COLOR = 0xff9f1a;       // desired contact not achieved (not in the GLB)
const NORMAL_COLOR_OK = 0xa00000;
const NORMAL_COLOR_MISSED = 0xd07000;
const NORMAL_LENGTH_M = 0.025;       // drawn length of a surface normal [m]
const MARKER_RADIUS_M = 0.004;       // same as graspmatch.export.gltf.CONTACT_MARKER_RADIUS_M
const VIEW_AZIMUTH_DEG = 80;         // auto view: turned this far about up from the hand's side
const VIEW_ELEVATION_DEG = 25;       // ... and raised this far above the horizontal

const $ = (id) => document.getElementById(id);

// ---------------------------------------------------------------- status and errors

function setStatus(text, isError = false) {
  const el = $('status');
  el.textContent = text;
  el.classList.toggle('error', isError);
}

function fail(err) {
  const msg = (err && err.message) ? err.message : String(err);
  console.error(err);
  window.__graspmatchError = msg;
  document.body.dataset.error = msg;
  setStatus('error: ' + msg, true);
}

window.addEventListener('error', (e) => fail(e.error || e.message));
window.addEventListener('unhandledrejection', (e) => fail(e.reason));

// ---------------------------------------------------------------- reading the folder's files

function bytesFromBase64(b64) {
  const bin = atob(b64);
  const out = new Uint8Array(bin.length);
  for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
  return out;
}

async function readBytes(name) {
  if (EMBED) {
    const b64 = EMBED.files[name];
    if (b64 === undefined) throw new Error(`${name} is not embedded in this page`);
    return bytesFromBase64(b64).buffer;
  }
  const r = await fetch(name.split('/').map(encodeURIComponent).join('/'), { cache: 'no-store' });
  if (!r.ok) throw new Error(`${name}: HTTP ${r.status}`);
  return r.arrayBuffer();
}

async function readJSON(name) {
  const text = new TextDecoder().decode(await readBytes(name));
  try {
    return JSON.parse(text);
  } catch (e) {
    // Python's json writes Infinity / NaN, which JSON.parse refuses: read them as strings.
    try {
      return JSON.parse(text.replace(/(?<=[:\[,\s])(-?Infinity|NaN)(?=[,\]\s}])/g, '"$1"'));
    } catch (e2) {
      throw new Error(`${name}: not valid JSON (${e.message})`);
    }
  }
}

// ---------------------------------------------------------------- formatting

function esc(s) {
  return String(s).replace(/[&<>"']/g, (c) => ({ '&': '&amp;', '<': '&lt;', '>': '&gt;', '"': '&quot;', "'": '&#39;' }[c]));
}

function num(x, digits = 3) {
  if (typeof x === 'string') return x === 'Infinity' ? '\u221e' : x;
  if (x === null || x === undefined || Number.isNaN(x)) return '\u2013';
  if (!Number.isFinite(x)) return x > 0 ? '\u221e' : '-\u221e';
  return Number(x).toPrecision(digits).replace(/\.?0+(e|$)/, '$1');
}

function upVector(up) {
  const m = /^([+-])([xyz])$/.exec(String(up || '+z').trim());
  const v = new THREE.Vector3();
  if (!m) return v.set(0, 0, 1);
  v[m[2]] = m[1] === '-' ? -1 : 1;
  return v;
}

// ---------------------------------------------------------------- three.js scene

const canvas = $('view');
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
const scene = new THREE.Scene();
scene.background = new THREE.Color(BACKGROUND);
const camera = new THREE.PerspectiveCamera(35, 1, 0.001, 10);
scene.add(camera);
const hemi = new THREE.HemisphereLight(0xffffff, 0x80858f, 1.7);
scene.add(hemi);
const keyLight = new THREE.DirectionalLight(0xffffff, 1.9);
const keyTarget = new THREE.Object3D();
keyLight.position.set(0.5, 0.7, 0);      // camera frame: upper right of the eye ...
keyTarget.position.set(0, 0, -1);        // ... shining along the view
keyLight.target = keyTarget;
camera.add(keyLight, keyTarget);
const loader = new GLTFLoader();
let controls = null;

function renderNow() {
  renderer.render(scene, camera);
}

function painted() {
  return new Promise((resolve) => requestAnimationFrame(() => requestAnimationFrame(resolve)));
}

function resize() {
  const w = Math.max(canvas.clientWidth, 1);
  const h = Math.max(canvas.clientHeight, 1);
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
  renderNow();
}

// ---------------------------------------------------------------- state

const state = {
  data: null,          // grasps.json
  region: null,        // _viewer/region.json
  up: new THREE.Vector3(0, 0, 1),
  ranked: [],          // data.grasps
  views: new Map(),    // rank -> view (see graspView)
  current: null,       // the view on screen
  currentRank: null,
  regionMesh: null,
  framed: false,
  ready: false,
  token: 0,
};

function namedAncestor(o, prefixes) {
  for (let p = o; p; p = p.parent) {
    if (prefixes.some((s) => p.name === s || p.name.startsWith(s + '_'))) return p.name;
  }
  return '';
}

// One grasp's 3-D content: the GLB scene, plus missed-contact markers and surface normals
// drawn from grasps.json.
async function graspView(g) {
  if (state.views.has(g.rank)) return state.views.get(g.rank);
  const gltf = await loader.parseAsync(await readBytes(g.glb), '');
  const root = new THREE.Group();
  root.add(gltf.scene);
  const view = { root, object: null, hand: [], contactSpheres: [], missed: new THREE.Group(), normals: new THREE.Group() };
  gltf.scene.traverse((o) => {
    if (!o.isMesh) return;
    const n = namedAncestor(o, ['object', 'hand', 'contact']);
    if (n === 'object') view.object = o;
    else if (n.startsWith('hand')) view.hand.push(o);
    else if (n.startsWith('contact')) view.contactSpheres.push(o);
  });
  if (!view.object) throw new Error(`${g.glb}: no node named "object"`);
  if (!view.hand.length) throw new Error(`${g.glb}: no hand_* nodes`);
  const ball = new THREE.SphereGeometry(MARKER_RADIUS_M, 16, 12);
  const missedMat = new THREE.MeshStandardMaterial({ color: MISSED_COLOR, roughness: 0.5 });
  for (const c of g.contacts || []) {
    const p = new THREE.Vector3(...c.position);
    if (!c.achieved) {
      const m = new THREE.Mesh(ball, missedMat);
      m.position.copy(p);
      m.name = `missed_${c.name}`;
      view.missed.add(m);
    }
    const n = new THREE.Vector3(...c.normal);
    if (n.lengthSq() > 0) {
      const color = c.achieved ? NORMAL_COLOR_OK : NORMAL_COLOR_MISSED;
      const arrow = new THREE.ArrowHelper(n.normalize(), p, NORMAL_LENGTH_M, color, 0.25 * NORMAL_LENGTH_M, 0.12 * NORMAL_LENGTH_M);
      // Drawn over everything: a contact normal starts where hand and object meet, so both hide it.
      arrow.traverse((o) => { if (o.material) { o.material.depthTest = false; o.renderOrder = 10; } });
      view.normals.add(arrow);
    }
  }
  root.add(view.missed, view.normals);
  state.views.set(g.rank, view);
  return view;
}

// The region's faces, cut out of the object node's triangles and drawn over them.
function buildRegionMesh(objectMesh) {
  const reg = state.region;
  if (!reg || reg.error || !reg.faces || !reg.faces.length) return null;
  const geo = objectMesh.geometry;
  const pos = geo.getAttribute('position');
  const nrm = geo.getAttribute('normal');
  const idx = geo.getIndex();
  const nTri = idx ? idx.count / 3 : pos.count / 3;
  if (reg.n_faces !== nTri) {
    reg.error = `region faces refer to ${reg.n_faces} triangles, the GLB object has ${nTri}`;
    return null;
  }
  const P = new Float32Array(reg.faces.length * 9);
  const N = nrm ? new Float32Array(reg.faces.length * 9) : null;
  reg.faces.forEach((f, i) => {
    for (let k = 0; k < 3; k++) {
      const v = idx ? idx.getX(3 * f + k) : 3 * f + k;
      P.set([pos.getX(v), pos.getY(v), pos.getZ(v)], 9 * i + 3 * k);
      if (N) N.set([nrm.getX(v), nrm.getY(v), nrm.getZ(v)], 9 * i + 3 * k);
    }
  });
  const g = new THREE.BufferGeometry();
  g.setAttribute('position', new THREE.BufferAttribute(P, 3));
  if (N) g.setAttribute('normal', new THREE.BufferAttribute(N, 3));
  else g.computeVertexNormals();
  const mat = new THREE.MeshStandardMaterial({
    color: REGION_COLOR, roughness: 0.7, side: THREE.DoubleSide,
    polygonOffset: true, polygonOffsetFactor: -2, polygonOffsetUnits: -4,
  });
  const mesh = new THREE.Mesh(g, mat);
  objectMesh.updateWorldMatrix(true, false);
  mesh.applyMatrix4(objectMesh.matrixWorld);
  mesh.name = 'region';
  return mesh;
}

function applyToggles() {
  const v = state.current;
  if (v) {
    const hand = $('toggle-hand').checked;
    const contacts = $('toggle-contacts').checked;
    v.hand.forEach((m) => { m.visible = hand; });
    v.contactSpheres.forEach((m) => { m.visible = contacts; });
    v.missed.visible = contacts;
    v.normals.visible = $('toggle-normals').checked;
  }
  if (state.regionMesh) state.regionMesh.visible = $('toggle-region').checked;
}

// Camera: look at the whole grasp from a 3/4 view (turned from the hand's side about the up axis,
// raised a little), far enough that the bounding sphere fills the view.
function autoDirection(view) {
  const up = state.up;
  const objC = new THREE.Box3().setFromObject(view.object).getCenter(new THREE.Vector3());
  const handBox = new THREE.Box3();
  view.hand.forEach((m) => handBox.expandByObject(m));
  const side = handBox.getCenter(new THREE.Vector3()).sub(objC);
  side.addScaledVector(up, -side.dot(up));
  if (side.lengthSq() < 1e-12) side.set(1, 0, 0).addScaledVector(up, -up.x);
  if (side.lengthSq() < 1e-12) side.set(0, 1, 0);
  side.normalize().applyAxisAngle(up, THREE.MathUtils.degToRad(VIEW_AZIMUTH_DEG));
  const el = THREE.MathUtils.degToRad(VIEW_ELEVATION_DEG);
  return side.multiplyScalar(Math.cos(el)).addScaledVector(up, Math.sin(el)).normalize();
}

function frame(view) {
  const sphere = new THREE.Box3().setFromObject(view.root).getBoundingSphere(new THREE.Sphere());
  const dir = autoDirection(view);
  const vfov = THREE.MathUtils.degToRad(camera.fov);
  const hfov = 2 * Math.atan(Math.tan(vfov / 2) * camera.aspect);
  const dist = 1.05 * sphere.radius / Math.sin(Math.min(vfov, hfov) / 2);
  controls.target.copy(sphere.center);
  camera.position.copy(sphere.center).addScaledVector(dir, dist);
  camera.near = dist / 100;
  camera.far = dist * 100;
  camera.updateProjectionMatrix();
  controls.update();
  state.framed = true;
}

// ---------------------------------------------------------------- panel

function alphaCells(alphas) {
  return (alphas || []).map((a) => num(a, 3)).join(' \u00b7 ');
}

function fillTables() {
  const d = state.data;
  const obj = d.object || {};
  $('title').textContent = `${obj.name || 'object'}: ${state.ranked.length} ranked grasp${state.ranked.length === 1 ? '' : 's'}`;
  const bits = [];
  if (obj.mass_kg !== undefined) bits.push(`mass ${num(obj.mass_kg)} kg`);
  if (obj.up) bits.push(`up ${obj.up}`);
  if (d.parameters && d.parameters.mode) bits.push(`${d.parameters.mode} mode`);
  if (d.seconds && d.seconds.total !== undefined) bits.push(`${num(d.seconds.total)} s`);
  $('subtitle').textContent = bits.join(' \u00b7 ');
  const nw = Math.max(0, ...state.ranked.map((g) => ((g.quality || {}).alphas || []).length));
  $('task-name').textContent = d.parameters && d.parameters.task ? `(task: ${d.parameters.task}, ${nw} wrench${nw === 1 ? '' : 'es'})` : '';
  $('alpha-head').innerHTML = `&alpha;<sub>1</sub>&hellip;&alpha;<sub>${nw}</sub>`;
  const body = $('grasps').tBodies[0];
  body.innerHTML = '';
  for (const g of state.ranked) {
    const q = g.quality || {};
    const tr = document.createElement('tr');
    tr.dataset.rank = String(g.rank);
    tr.className = 'grasp-row';
    tr.innerHTML = `<td class="num">${esc(g.rank)}</td><td>${esc(g.pose)}<span class="muted"> c${esc(g.cluster)}</span>`
      + (g.simulation ? ` <span class="${g.simulation.held ? 'yes' : 'no'}">${g.simulation.error ? 'sim error' : (g.simulation.held ? 'held' : 'not held')}</span>` : '')
      + '</td>'
      + `<td class="num">${esc(num(q.Q))}</td><td class="alphas">${esc(alphaCells(q.alphas))}</td>`
      + `<td class="num">${esc(g.contacts_achieved)}/${esc(g.contacts_desired)}</td>`;
    tr.addEventListener('click', () => select(g.rank));
    body.appendChild(tr);
  }
  const rej = d.rejected || [];
  $('rejected-count').textContent = String(rej.length);
  const rb = $('rejected').tBodies[0];
  rb.innerHTML = rej.map((g) => `<tr><td>${esc(g.pose)}</td><td class="num">${esc(g.cluster)}</td>`
    + `<td class="num">${esc(g.contacts_achieved)}/${esc(g.contacts_desired)}</td>`
    + `<td class="small">${esc((g.quality || {}).reason || '')}</td></tr>`).join('');
  $('footer').textContent = `graspmatch ${d.graspmatch_version || ''} \u00b7 three.js r${THREE.REVISION}`
    + (EMBED ? ' \u00b7 exported page (self-contained)' : ' \u00b7 served');
}

function simText(s) {
  if (s.error) return `error: ${s.error}`;
  return `${s.held ? 'held' : 'not held'} under gravity, ${s.held_directions}/6 directions held`;
}

function fillDetails(g) {
  const q = g.quality || {};
  const alphas = (q.alphas || []).map((a, i) => `<tr><td>&alpha;<sub>${i + 1}</sub></td><td class="num">${esc(num(a, 4))}</td></tr>`).join('');
  const contacts = (g.contacts || []).map((c) => `<tr><td>${esc(c.name)}</td>`
    + `<td class="${c.achieved ? 'yes' : 'no'}">${c.achieved ? 'achieved' : 'missed'}</td>`
    + `<td class="num">${esc(num(1000 * c.distance, 2))} mm</td></tr>`).join('');
  const match = g.match || {};
  $('details').innerHTML = `<h2>Grasp #${esc(g.rank)}: ${esc(g.pose)}, cluster ${esc(g.cluster)}</h2>
    <dl>
      <dt>Q</dt><dd>${esc(num(q.Q, 4))}</dd>
      <dt>&epsilon; (Ferrari-Canny)</dt><dd>${esc(num(q.epsilon, 3))}</dd>
      <dt>contacts</dt><dd>${esc(g.contacts_achieved)} of ${esc(g.contacts_desired)} achieved</dd>
      <dt>max penetration</dt><dd>${esc(num(1000 * g.max_penetration_m, 2))} mm</dd>
      <dt>shape match E<sup>w</sup></dt><dd>${esc(num(match.Ew, 3))}</dd>
      <dt>cluster size</dt><dd>${esc(g.cluster_size ?? '\u2013')}</dd>
      ${q.reason ? `<dt>note</dt><dd>${esc(q.reason)}</dd>` : ''}
      ${g.simulation ? `<dt>simulation</dt><dd class="${g.simulation.held ? 'yes' : 'no'}">${esc(simText(g.simulation))}</dd>` : ''}
    </dl>
    <h3>&alpha; per task wrench</h3><table class="small"><tbody>${alphas}</tbody></table>
    <h3>Contacts</h3><table class="small"><tbody>${contacts}</tbody></table>`;
}

function markRow(rank, cls, on) {
  for (const tr of $('grasps').tBodies[0].rows) tr.classList.toggle(cls, on && tr.dataset.rank === String(rank));
}

// ---------------------------------------------------------------- selecting a grasp

async function select(rank) {
  const g = state.ranked.find((x) => x.rank === rank);
  if (!g) return;
  const token = ++state.token;
  markRow(rank, 'loading', true);
  setStatus(`loading grasp #${rank}\u2026`);
  const view = await graspView(g);
  if (token !== state.token) return;           // a later click won
  if (state.current) scene.remove(state.current.root);
  scene.add(view.root);
  state.current = view;
  state.currentRank = rank;
  if (state.region && !state.regionMesh && !state.region.error) {
    state.regionMesh = buildRegionMesh(view.object);
    if (state.regionMesh) scene.add(state.regionMesh);
    describeRegion();
  }
  applyToggles();
  if (!state.framed || !$('toggle-keep-view').checked) frame(view);
  markRow(rank, 'loading', false);
  markRow(rank, 'selected', true);
  fillDetails(g);
  renderNow();
  await painted();
  if (token !== state.token) return;
  document.body.dataset.shown = String(rank);
  setStatus(`grasp #${rank} (${g.pose}), Q = ${num((g.quality || {}).Q)}`);
  if (!state.ready) {
    state.ready = true;
    window.__graspmatchReady = true;
    document.body.dataset.ready = 'true';
  }
}

function describeRegion() {
  const reg = state.region;
  const box = $('toggle-region');
  const label = $('region-label');
  let text = null;
  if (!reg) text = 'region (none: whole object)';
  else if (reg.error) text = `region (not shown: ${reg.error})`;
  if (text !== null) {
    box.checked = false;
    box.disabled = true;
    label.classList.add('disabled');
    label.lastChild.textContent = ' ' + text;
  } else {
    label.lastChild.textContent = ` region${reg.name ? ' "' + reg.name + '"' : ''} (${reg.faces.length} faces)`;
  }
}

function step(delta) {
  const i = state.ranked.findIndex((g) => g.rank === state.currentRank);
  const j = Math.min(state.ranked.length - 1, Math.max(0, i + delta));
  if (j !== i) select(state.ranked[j].rank);
}

// ---------------------------------------------------------------- start

async function main() {
  state.data = await readJSON(GRASPS_JSON);
  if (state.data.format !== 'graspmatch.grasps') throw new Error(`${GRASPS_JSON}: format is ${state.data.format}, not graspmatch.grasps`);
  state.ranked = state.data.grasps || [];
  if (!state.ranked.length) throw new Error(`${GRASPS_JSON} holds no ranked grasp`);
  state.region = await readJSON(REGION_JSON);
  state.up = upVector((state.data.object || {}).up);
  camera.up.copy(state.up);
  hemi.position.copy(state.up);
  controls = new OrbitControls(camera, canvas);
  controls.enableDamping = false;
  controls.addEventListener('change', renderNow);
  fillTables();
  describeRegion();
  for (const id of ['toggle-hand', 'toggle-contacts', 'toggle-normals', 'toggle-region']) {
    $(id).addEventListener('change', () => { applyToggles(); renderNow(); });
  }
  $('reset-view').addEventListener('click', () => { if (state.current) { frame(state.current); renderNow(); } });
  window.addEventListener('keydown', (e) => {
    if (e.target && e.target.tagName === 'INPUT') return;
    if (e.key === 'ArrowDown') { step(1); e.preventDefault(); }
    if (e.key === 'ArrowUp') { step(-1); e.preventDefault(); }
    if (e.key === 'f' && state.current) { frame(state.current); renderNow(); }
  });
  new ResizeObserver(resize).observe(canvas);
  resize();
  await select(state.ranked[0].rank);
}

main().catch(fail);
