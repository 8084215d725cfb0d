// The live view in a real browser: a radiosity-server with a long solve of the Cornell
// box, `radiosity view` bridging it, and headless Chromium (puppeteer-core) loading the
// page. Checks that the picture is the scene (enough pixels off the background, many
// colours), that it changes as the solve converges (early against late), that the pause
// control pauses and resumes the solve, that the policy control switches the solve's
// policy epoch on the server (`radiosity status`), that a bad policy is refused on the page
// with the view going on, and that a control request without the page's header is
// refused. Screenshots go to OUT_DIR.
//
// With MODE `adaptive`, the solve is an adaptive one (--adaptive): the page draws its leaf
// mesh, and besides the early and late pictures (the scene, and different) the test
// checks that the leaves drawn grow, and that each picture's count of leaves is the
// server's at that snapshot, both as the stream said and as the server's CSV export of
// the paused solve has them (one row per leaf). The controls are checked in the plain
// mode only.
//
//   node view_test.mjs BIN_DIR WEB_VIEW_DIR OUT_DIR [MODE]
//
// Without chromium or web/view's node_modules it skips (exit 77), or fails when
// RADIOSITY_REQUIRE_NODE_TOOLS=1.
import { spawn, execFileSync } from 'node:child_process';
import { createRequire } from 'node:module';
import fs from 'node:fs';
import path from 'node:path';
import readline from 'node:readline';

const [bin, webView, out, mode = 'patches'] = process.argv.slice(2);
const adaptive = mode === 'adaptive';
const chromium = process.env.CHROMIUM || '/usr/bin/chromium';

function missing(what) {
  if (process.env.RADIOSITY_REQUIRE_NODE_TOOLS === '1') {
    console.error(`FAIL: ${what} (RADIOSITY_REQUIRE_NODE_TOOLS=1)`);
    process.exit(1);
  }
  console.log(`SKIP: ${what}`);
  process.exit(77);
}
if (!fs.existsSync(chromium)) missing(`no Chromium at ${chromium} (apt-get install chromium)`);
let puppeteer;
try {
  puppeteer = createRequire(path.join(webView, 'package.json'))('puppeteer-core');
} catch (e) {
  missing(`no puppeteer-core in ${webView}/node_modules (npm ci there)`);
}
if (!fs.existsSync(path.join(bin, 'view', 'three', 'three.module.js'))) {
  missing(`no three.js in ${bin}/view (npm ci in ${webView}, then reconfigure)`);
}

fs.mkdirSync(out, { recursive: true });
const children = [];
const t0 = Date.now();
const log = (what) => console.log(`${((Date.now() - t0) / 1000).toFixed(1)} s: ${what}`);
function fail(what) {
  console.error(`FAIL: ${what}`);
  for (const c of children) c.kill('SIGKILL');
  process.exit(1);
}
process.on('unhandledRejection', (e) => fail(e && e.stack ? e.stack : String(e)));
process.on('uncaughtException', (e) => fail(e && e.stack ? e.stack : String(e)));

// Starts a process and resolves with it and the first stdout line matching `pattern`.
function start(file, args, pattern) {
  const child = spawn(file, args, { stdio: ['ignore', 'pipe', 'inherit'] });
  children.push(child);
  return new Promise((resolve, reject) => {
    const lines = readline.createInterface({ input: child.stdout });
    lines.on('line', (line) => {
      const m = line.match(pattern);
      if (m) resolve({ child, match: m[1] });
    });
    child.on('exit', (code) => reject(new Error(`${file} exited with ${code} before ${pattern}`)));
  });
}
const radiosity = (...args) => execFileSync(path.join(bin, 'radiosity'), args, { encoding: 'utf8' });
const serverEpoch = () => {
  const m = radiosity('status', id, '--server', addr).match(/\(epoch (\d+),/);
  if (!m) fail('`radiosity status` shows no policy epoch');
  return Number(m[1]);
};

const server = await start(path.join(bin, 'radiosity-server'),
                           ['--listen', '127.0.0.1:0', '--threads', '1', '--log-level', 'warn'],
                           /^listening on (.*)$/);
const addr = server.match;
// Small batches and small patches, so that the first snapshots are visibly noisy; created
// paused, so that the page sees the solve from its first batch on. An adaptive solve
// starts from its default top cells (138 leaves on the Cornell box) and splits them as
// the batches come.
const id = radiosity('start', 'builtin:cornell', '--server', addr,
                     ...(adaptive ? ['--adaptive'] : ['--max-edge', '0.04']),
                     '--paths', '1000000000', '--batch-paths', '4096', '--seed', '1',
                     '--threads', '1', '--paused').trim();
const view = await start(path.join(bin, 'radiosity'),
                         ['view', '--server', addr, id, '--listen', '127.0.0.1:0'],
                         / at (http:\S+)$/);
const url = view.match;

const browser = await puppeteer.launch({
  executablePath: chromium,
  headless: true,
  args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader',
         '--ignore-gpu-blocklist'],
});
const page = await browser.newPage();
page.on('pageerror', (e) => fail(`the page threw: ${e.message}`));
page.on('console', (m) => { if (m.type() === 'error') console.error(`page: ${m.text()}`); });
await page.setViewport({ width: 640, height: 480 });
log(`browser started, loading ${url}`);
await page.goto(url, { waitUntil: 'load' });

// Waits for `condition` on the page; on a timeout fails naming what was awaited, what the
// page shows and what the server says.
async function waitPage(what, condition, timeout, ...args) {
  try {
    await page.waitForFunction(condition, { timeout, polling: 100 }, ...args);
  } catch (e) {
    const shown = await page.evaluate(() => ({
      view: { ...window.radiosityView },
      title: document.getElementById('title').textContent,
      button: document.getElementById('pause').textContent,
      controlError: document.getElementById('control-error').textContent,
      error: document.getElementById('error').textContent,
    }));
    let status;
    try {
      status = radiosity('status', id, '--server', addr).trim();
    } catch (f) {
      status = String(f);
    }
    fail(`${what}: not seen in ${timeout / 1000} s; the page: ${JSON.stringify(shown)}; ` +
         `\`radiosity status\`: ${status}`);
  }
}

await waitPage('the solve created paused', () => window.radiosityView.state === 'paused', 60000);

// The canvas's pixels (RGBA), read back from WebGL (preserveDrawingBuffer) after a frame.
async function pixels() {
  const b64 = await page.evaluate(async () => {
    await new Promise((r) => requestAnimationFrame(() => requestAnimationFrame(r)));
    const gl = document.getElementById('view');
    const c = document.createElement('canvas');
    c.width = gl.width; c.height = gl.height;
    const ctx = c.getContext('2d');
    ctx.drawImage(gl, 0, 0);
    const data = ctx.getImageData(0, 0, c.width, c.height).data;
    let s = '';
    for (let i = 0; i < data.length; i += 8192) s += String.fromCharCode(...data.subarray(i, i + 8192));
    return btoa(s);
  });
  return Buffer.from(b64, 'base64');
}
function describe(px) {
  let scene = 0;
  const colours = new Set();
  for (let i = 0; i < px.length; i += 4) {
    // The page's background is 0x202020.
    if (px[i] !== 0x20 || px[i + 1] !== 0x20 || px[i + 2] !== 0x20) ++scene;
    colours.add((px[i] << 16) | (px[i + 1] << 8) | px[i + 2]);
  }
  return { sceneFraction: scene / (px.length / 4), colours: colours.size };
}
async function shot(name) {
  const px = await pixels();
  await page.screenshot({ path: path.join(out, `${name}.png`) });
  const d = describe(px);
  const s = await page.evaluate(() => ({ ...window.radiosityView }));
  log(`${name}: snapshot ${s.snapshot}, paths ${s.paths}, ` +
              `${(100 * d.sceneFraction).toFixed(1)}% scene pixels, ${d.colours} colours`);
  if (d.sceneFraction < 0.2) fail(`${name}: the picture is mostly background`);
  if (d.colours < 20) fail(`${name}: only ${d.colours} colours`);
  return { px, paths: s.paths, leaves: s.leaves };
}

// Adaptive: once paused, the page's picture is of the paused solve's mesh: as many leaves
// drawn as the stream's snapshot counted, and as the server's CSV has rows now.
async function pausedLeaves(name) {
  const file = path.join(out, `${name}.csv`);
  radiosity('result', id, '--server', addr, '--csv', file);
  const rows = fs.readFileSync(file, 'utf8').trim().split('\n').length - 1;
  try {
    await page.waitForFunction((n) => window.radiosityView.leaves === n,
                               { timeout: 30000, polling: 100 }, rows);
  } catch (e) {
    const s = await page.evaluate(() => ({ ...window.radiosityView }));
    fail(`${name}: the page draws ${s.leaves} leaves, the paused solve has ${rows}`);
  }
  const s = await page.evaluate(() => ({ ...window.radiosityView }));
  log(`${name}: ${s.leaves} leaves drawn, ${s.serverLeaves} in the stream's snapshot, ` +
      `${rows} in the server's CSV`);
  if (s.serverLeaves !== s.leaves) {
    fail(`${name}: the page draws ${s.leaves} leaves, its snapshot counts ${s.serverLeaves}`);
  }
  const shown = await page.$eval('#leaves', (e) => e.textContent);
  if (!shown.startsWith(`${rows} leaves`)) fail(`${name}: the overlay says "${shown}"`);
  return rows;
}

// The pause button reads "resume" while paused: pressing it starts the solve, and pressing
// it again as soon as the first colours show pauses it early on, for the early picture.
// The button must stay where it is while the text around it changes: a click lands where
// the button was when it was aimed, a few milliseconds before it is sent.
const pauseTop = async () => (await (await page.$('#pause')).boundingBox()).y;
const pausedTop = await pauseTop();
await page.click('#pause');
await waitPage('the first running snapshot', () => window.radiosityView.snapshot >= 0 &&
               window.radiosityView.state === 'running', 60000);
const runningTop = await pauseTop();
if (runningTop !== pausedTop) {
  fail(`the pause button moved from y = ${pausedTop} to ${runningTop} px as the solve started`);
}
await page.click('#pause');
await waitPage('the early pause', () => window.radiosityView.state === 'paused', 60000);
if (!/: paused/.test(radiosity('status', id, '--server', addr))) fail('pause did not pause it');
const earlyLeaves = adaptive ? await pausedLeaves('early') : 0;
const early = await shot('early');
await page.click('#pause');
await waitPage('the resumed solve', () => window.radiosityView.state === 'running', 60000);
await waitPage('the late picture\'s paths',
               (p) => window.radiosityView.paths >= Math.max(10 * p, 3e6), 90000, early.paths);
if (adaptive) {
  // Paused for the late picture too, so that the server's count is that of the picture.
  await page.click('#pause');
  await waitPage('the late pause', () => window.radiosityView.state === 'paused', 60000);
  const lateLeaves = await pausedLeaves('late');
  if (lateLeaves <= earlyLeaves) {
    fail(`the mesh did not grow: ${earlyLeaves} leaves early, ${lateLeaves} late`);
  }
}
const late = await shot('late');
let changed = 0, sum = 0;
for (let i = 0; i < early.px.length; i += 4) {
  const d = Math.abs(early.px[i] - late.px[i]) + Math.abs(early.px[i + 1] - late.px[i + 1]) +
            Math.abs(early.px[i + 2] - late.px[i + 2]);
  if (d > 0) ++changed;
  sum += d;
}
const pixelsN = early.px.length / 4;
console.log(`early against late: ${(100 * changed / pixelsN).toFixed(1)}% of pixels differ, ` +
            `mean |difference| ${(sum / pixelsN / 3).toFixed(2)} per channel`);
if (changed < 0.05 * pixelsN) fail('the picture hardly changed as the solve converged');

if (!adaptive) {

// The policy control: a new epoch on the server, shown by the page too.
const before = serverEpoch();
await page.$eval('#policy', (e) => { e.value = 'constant:0.5'; });
await page.click('#apply-policy');
await waitPage('the new policy epoch', (b) => window.radiosityView.policyEpoch > b, 60000, before);
const after = serverEpoch();
console.log(`policy epoch on the server: ${before} before, ${after} after the control`);
if (after <= before) fail('the policy control did not change the epoch on the server');
const error = await page.$eval('#overlay', (e) =>
  [...e.querySelectorAll('.error')].map((x) => x.textContent).join(''));
if (error) fail(`the page shows an error: ${error}`);

// A bad policy is refused with the server's message on the page, and the view goes on.
await page.$eval('#policy', (e) => { e.value = 'constant:7'; });
await page.click('#apply-policy');
await waitPage('the bad policy\'s refusal',
               () => document.getElementById('control-error').textContent !== '', 60000);
const refusal = await page.$eval('#control-error', (e) => e.textContent);
log(`a bad policy: ${refusal}`);
if (!/constant/.test(refusal)) fail(`the refusal does not name the policy: ${refusal}`);
const shown = await page.evaluate(() => window.radiosityView.snapshot);
await waitPage('a snapshot after the refusal', (n) => window.radiosityView.snapshot > n, 60000,
               shown);
// A control without the page's header (another site's form, say) is refused.
const forged = await fetch(`${url}pause`, { method: 'POST', body: '' });
if (forged.status !== 403) fail(`a POST without the page's header got ${forged.status}`);
if (!/: running/.test(radiosity('status', id, '--server', addr))) fail('a forged POST paused it');
}

await browser.close();
// Both stop cleanly on SIGTERM (under ASan: nothing leaked).
for (const { child } of [view, server]) {
  const code = await new Promise((resolve) => { child.once('exit', (c) => resolve(c)); child.kill('SIGTERM'); });
  if (code !== 0) fail(`${child.spawnargs[1]} exited with ${code} on SIGTERM`);
}
console.log('ok');
