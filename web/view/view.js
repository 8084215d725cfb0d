// The page's script: builds the scene's mesh once from /scene (every patch a polygon of its
// own vertices, fanned into triangles), then polls /state and recolours the patches with
// the colours the bridge tone-mapped as `radiosity solve --png` does. The controls post to
// the bridge, which sends UpdateSolve to the server. An adaptive solve's scene is its leaf
// mesh, which grows: /state names the mesh version its colours are for, and the page
// fetches /scene again when that differs from the mesh it draws.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';

const $ = (id) => document.getElementById(id);
const canvas = $('view');
// The colours come sRGB-encoded already: no colour management on the way to the screen.
THREE.ColorManagement.enabled = false;
const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
renderer.outputColorSpace = THREE.LinearSRGBColorSpace;
renderer.setPixelRatio(window.devicePixelRatio);
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x202020);
const camera = new THREE.PerspectiveCamera(40, 1, 0.01, 100);
const controls = new OrbitControls(camera, canvas);

let colors = null;      // the mesh's colour attribute
let firstVertex = null; // per patch, its first vertex in the mesh
let counts = null;      // per patch, its vertex count
let shownSnapshot = -1;
let mesh = null;        // the three.js mesh drawn
let meshVersion = null; // an adaptive solve's: the version of the leaves drawn
let loading = null;     // a /scene fetch in flight
// For tests; adaptive solves add leaves (polygons drawn) and serverLeaves (the server's
// count at the snapshot whose colours are shown).
window.radiosityView = { snapshot: -1, paths: 0, policyEpoch: null, state: null };

function resize() {
  const w = canvas.clientWidth, h = canvas.clientHeight;
  renderer.setSize(w, h, false);
  camera.aspect = w / h;
  camera.updateProjectionMatrix();
}

// The camera of the PNG when the scene has none (engine DefaultCamera): the whole scene
// framed from its +z side with a 40 degree field of view. Back faces are culled, so a
// closed box shows its inside, as in the PNG.
function frame(box) {
  const center = box.getCenter(new THREE.Vector3());
  const ext = box.getSize(new THREE.Vector3());
  const half = 0.5 * Math.max(ext.x, ext.y) * 1.1;
  const dist = half / Math.tan((20 * Math.PI) / 180) + 0.5 * ext.z;
  camera.position.set(center.x, center.y, center.z + dist);
  camera.near = dist / 1000;
  camera.far = dist * 10;
  controls.target.copy(center);
  controls.update();
}

async function loadScene() {
  const g = await (await fetch('/scene', { cache: 'no-store' })).json();
  if (mesh) {
    scene.remove(mesh);
    mesh.geometry.dispose();
  }
  meshVersion = g.mesh_version === undefined ? null : g.mesh_version;
  counts = g.vertex_counts;
  firstVertex = new Uint32Array(counts.length);
  const indices = [];
  let v = 0;
  counts.forEach((n, p) => {
    firstVertex[p] = v;
    for (let k = 1; k + 1 < n; ++k) indices.push(v, v + k, v + k + 1);
    v += n;
  });
  const geometry = new THREE.BufferGeometry();
  geometry.setAttribute('position', new THREE.Float32BufferAttribute(g.positions, 3));
  colors = new THREE.BufferAttribute(new Uint8Array(v * 3), 3, true);
  geometry.setAttribute('color', colors);
  geometry.setIndex(indices);
  geometry.computeBoundingBox();
  const material = new THREE.MeshBasicMaterial({ vertexColors: true, side: THREE.FrontSide });
  mesh = new THREE.Mesh(geometry, material);
  scene.add(mesh);
  // The camera is framed once, on the first mesh with something in it: a growing mesh
  // covers the same surfaces, and a user's orbit is kept.
  if (counts.length && !framed) {
    frame(geometry.boundingBox);
    framed = true;
  }
}
let framed = false;

function recolour(rgb) {
  const a = colors.array;
  for (let p = 0; p < counts.length; ++p) {
    for (let k = 0; k < counts[p]; ++k) {
      const o = (firstVertex[p] + k) * 3;
      a[o] = rgb[p * 3]; a[o + 1] = rgb[p * 3 + 1]; a[o + 2] = rgb[p * 3 + 2];
    }
  }
  colors.needsUpdate = true;
}

// The newest snapshot shown. Polls and controls fetch /state on connections of their
// own, so an answer can arrive after a newer one: it is dropped, or the page (and its
// pause button) would go back to a state the solve has left.
let newestSnapshot = -1;

function showState(s) {
  if (s.snapshot !== null && s.snapshot < newestSnapshot) return;
  if (s.snapshot !== null) newestSnapshot = s.snapshot;
  if (s.snapshot === null) {
    $('title').textContent = 'waiting for the first snapshot…';
  } else {
    $('title').textContent = `snapshot ${s.snapshot}: ${s.state}` +
      (s.stop_reason ? ` (${s.stop_reason})` : '');
    const err = s.relative_standard_error;
    $('progress').textContent =
      `${s.progress}\npolicy ${s.policy}, epoch ${s.policy_epoch}` +
      `\nrelative standard error ${err === null ? '∞' : err.toPrecision(4)}` +
      (s.variance_unreliable ? '  (VARIANCE UNRELIABLE)' : '');
    $('pause').textContent = s.state === 'paused' ? 'resume' : 'pause';
    if (s.mesh_version !== undefined && s.mesh_version !== meshVersion && !loading) {
      // The leaves changed: their polygons first, the colours at the next poll.
      loading = loadScene().finally(() => { loading = null; });
    }
    const fits = s.mesh_version === undefined ||
                 (s.mesh_version === meshVersion && s.colors && s.colors.length === counts.length * 3);
    if (s.colors && fits && s.snapshot !== shownSnapshot) {
      recolour(s.colors);
      shownSnapshot = s.snapshot;
      render();
      window.radiosityView.paths = s.paths;  // of the colours shown
      if (s.mesh_version !== undefined) {
        Object.assign(window.radiosityView, { leaves: counts.length, serverLeaves: s.server_leaves });
        $('leaves').textContent = `${counts.length} leaves drawn (mesh version ${meshVersion})`;
      }
    }
    Object.assign(window.radiosityView,
                  { snapshot: shownSnapshot, policyEpoch: s.policy_epoch, state: s.state });
  }
  $('error').textContent = s.error || '';
}

async function poll() {
  try {
    showState(await (await fetch('/state', { cache: 'no-store' })).json());
  } catch (e) {
    $('error').textContent = `the bridge does not answer: ${e}`;
  }
  setTimeout(poll, 250);
}

// A control's request, with the header the bridge asks of its controls; the bridge's
// refusal (a bad policy, pausing a finished solve) is shown as it came.
async function post(path, body) {
  const r = await fetch(path, { method: 'POST', body, headers: { 'Content-Type': 'text/plain', 'X-Radiosity-View': '1' } });
  const answer = await r.json();
  // Kept until the next control: the polls rewrite only the bridge's own error.
  $('control-error').textContent = r.ok ? '' : `${path}: ${answer.error}`;
  showState(await (await fetch('/state', { cache: 'no-store' })).json());
}

$('apply-policy').addEventListener('click', () => post('/policy', $('policy').value.trim()));
$('pause').addEventListener('click', () =>
  post($('pause').textContent === 'resume' ? '/resume' : '/pause', ''));

// Frames are drawn when something changed (new colours, the camera, the window), not
// continuously: a software-rendered browser would spend a core on it.
let frameQueued = false;
function render() {
  if (frameQueued) return;
  frameQueued = true;
  requestAnimationFrame(() => {
    frameQueued = false;
    renderer.render(scene, camera);
  });
}

controls.addEventListener('change', render);
window.addEventListener('resize', () => { resize(); render(); });
resize();
loadScene().then(() => { render(); poll(); },
                 (e) => { $('error').textContent = `cannot load the scene: ${e}`; });
