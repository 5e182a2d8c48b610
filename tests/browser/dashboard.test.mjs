// The dashboard end to end in a real browser: Debian's chromium (headless,
// WebGL through SwiftShader) driven by playwright-core, against the real
// isostreamd, isostream gateway and isostream dashboard on loopback/ipc.
//
//   node tests/browser/dashboard.test.mjs BUILD_DIR [SCREENSHOT.png]
//
// Checks: the page loads and WebGL renders; the triangles and bricks the
// page holds equal the daemon's isostream_triangles / isostream_bricks; a
// frame sent reaches the page with a daemon-to-page lag under a second; two
// pages at once; the isovalue slider starts a new epoch the page shows; the
// screenshot shows a surface (not blank, not an error page); a killed and
// restarted daemon, and a restarted dashboard, are recovered from.
// Exit 0 = all passed; 77 = chromium or playwright-core missing (skipped).
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import net from 'node:net';
import os from 'node:os';
import path from 'node:path';
import zlib from 'node:zlib';
import { fileURLToPath } from 'node:url';

const here = path.dirname(fileURLToPath(import.meta.url));
const build = path.resolve(process.argv[2] || 'build');
const tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'isostream-browser-'));
const shotPath = process.argv[3] ? path.resolve(process.argv[3]) : path.join(tmp, 'dashboard.png');
const chromiumPath = process.env.CHROMIUM || '/usr/bin/chromium';

let chromium;
try {
  ({ chromium } = await import(path.join(here, 'node_modules', 'playwright-core', 'index.mjs')));
} catch (e) {
  console.log('SKIP: playwright-core is not installed (deploy/install-deps.sh runs npm ci in tests/browser)');
  process.exit(77);
}
if (!fs.existsSync(chromiumPath)) {
  console.log(`SKIP: no chromium at ${chromiumPath} (Debian package chromium)`);
  process.exit(77);
}

// --- helpers -------------------------------------------------------------------
const sleep = (ms) => new Promise((r) => setTimeout(r, ms));
const procs = new Set();
let failures = 0;
function check(ok, what) {
  console.log(`${ok ? 'ok  ' : 'FAIL'} ${what}`);
  if (!ok) failures++;
  return ok;
}
// A step whose condition the waitFor before it already enforced (it throws).
function reached(what) { console.log(`ok   ${what}`); }
function freePort() {
  return new Promise((resolve) => {
    const s = net.createServer();
    s.listen(0, '127.0.0.1', () => { const p = s.address().port; s.close(() => resolve(p)); });
  });
}
function start(name, argv) {
  const log = fs.openSync(path.join(tmp, name + '.log'), 'a');
  const p = spawn(argv[0], argv.slice(1), { stdio: ['ignore', log, log] });
  p.name = name;
  p.exited = new Promise((resolve) => p.on('exit', (code, signal) => { procs.delete(p); resolve(code ?? 128 + os.constants.signals[signal]); }));
  procs.add(p);
  return p;
}
function logOf(name) { try { return fs.readFileSync(path.join(tmp, name + '.log'), 'utf8'); } catch { return ''; } }
async function waitFor(what, fn, ms = 15000) {
  const end = Date.now() + ms;
  let last;
  while (Date.now() < end) {
    try { last = await fn(); if (last) return last; } catch (e) { last = e.message; }
    await sleep(100);
  }
  throw new Error(`timed out after ${ms} ms waiting for ${what} (last: ${JSON.stringify(last)})`);
}
async function metrics(port) {
  const r = await fetch(`http://127.0.0.1:${port}/metrics`);
  const text = await r.text();
  const get = (name) => { const m = text.match(new RegExp(`^${name} (\\S+)$`, 'm')); return m ? Number(m[1]) : NaN; };
  return { triangles: get('isostream_triangles'), bricks: get('isostream_bricks'), epoch: get('isostream_epoch'),
           accepted: get('isostream_frames_accepted_total') };
}
const pageState = (page) => page.evaluate(() => {
  const s = window.isostream;
  return s && { connected: s.connected, ready: s.ready, webgl: s.webgl, epoch: s.epoch, seq: s.seq, bricks: s.bricks,
                triangles: s.triangles, brickMessages: s.brickMessages, lastLagMs: s.lastLagMs, reconnects: s.reconnects,
                daemonUp: s.status ? s.status.connected : null, daemon: s.daemon, lastControl: s.lastControl };
});
// The page holds exactly the daemon's surface (same triangle and brick count).
async function converged(page, mport, what) {
  let m, s;
  await waitFor(what, async () => {
    [m, s] = [await metrics(mport), await pageState(page)];
    return s.ready && s.triangles === m.triangles && s.bricks === m.bricks && m.triangles > 0;
  });
  return { m, s };
}

// A decoded PNG's fraction of pixels unlike the background, and its colours.
function pngStats(file) {
  const buf = fs.readFileSync(file);
  if (buf.readUInt32BE(0) !== 0x89504e47) throw new Error(`${file} is not a PNG`);
  let off = 8, width = 0, height = 0, type = 0;
  const idat = [];
  while (off < buf.length) {
    const len = buf.readUInt32BE(off), kind = buf.toString('ascii', off + 4, off + 8);
    const data = buf.subarray(off + 8, off + 8 + len);
    if (kind === 'IHDR') { width = data.readUInt32BE(0); height = data.readUInt32BE(4); type = data[9]; if (data[8] !== 8) throw new Error('PNG bit depth ' + data[8]); }
    if (kind === 'IDAT') idat.push(data);
    off += 12 + len;
  }
  const bpp = type === 6 ? 4 : type === 2 ? 3 : 0;
  if (!bpp) throw new Error('PNG colour type ' + type);
  const raw = zlib.inflateSync(Buffer.concat(idat)), stride = width * bpp, px = Buffer.alloc(stride * height);
  for (let y = 0; y < height; y++) {
    const f = raw[y * (stride + 1)], src = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    for (let x = 0; x < stride; x++) {
      const a = x >= bpp ? px[y * stride + x - bpp] : 0, b = y > 0 ? px[(y - 1) * stride + x] : 0;
      const c = x >= bpp && y > 0 ? px[(y - 1) * stride + x - bpp] : 0;
      let v = src[x];
      if (f === 1) v += a; else if (f === 2) v += b; else if (f === 3) v += (a + b) >> 1;
      else if (f === 4) { const p = a + b - c, pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c); v += pa <= pb && pa <= pc ? a : pb <= pc ? b : c; }
      px[y * stride + x] = v & 255;
    }
  }
  const bg = [px[stride * (height - 1) + stride - bpp], px[stride * (height - 1) + stride - bpp + 1], px[stride * (height - 1) + stride - bpp + 2]];
  let differ = 0; const colours = new Set();
  for (let i = 0; i < width * height; i++) {
    const r = px[i * bpp], g = px[i * bpp + 1], b = px[i * bpp + 2];
    if (Math.abs(r - bg[0]) + Math.abs(g - bg[1]) + Math.abs(b - bg[2]) > 30) differ++;
    if (colours.size < 5000) colours.add((r << 16) | (g << 8) | b);
  }
  return { width, height, foreground: differ / (width * height), colours: colours.size };
}

// --- the run ---------------------------------------------------------------------
const ep = (n) => `ipc://${tmp}/${n}`;
const mport = await freePort(), hport = await freePort();
const daemonArgs = [path.join(build, 'server/isostreamd'), '--field', 'six-peaks', '--n', '48', '--iso', '0', '--brick', '8',
  '--tick-ms', '20', '--frames', ep('f'), '--publish', ep('p'), '--snapshot', ep('s'), '--metrics', `127.0.0.1:${mport}`,
  '--missing', 'estimate', '--log-level', 'warn'];
const dashboardArgs = [path.join(build, 'client/isostream'), 'dashboard', '--publish', ep('p'), '--snapshot', ep('s'),
  '--http', `127.0.0.1:${hport}`, '--daemon-metrics', `http://127.0.0.1:${mport}/metrics`, '--control', '--quiet'];
const gateway = (id, count, evolve, box = 8) => start('gateway-' + id, [path.join(build, 'client/isostream'), 'gateway', '--field',
  'six-peaks', '--n', '48', '--evolve', evolve, '--dropout', '0.05', '--box', String(box), '--rate', '200', '--count', String(count),
  '--connect', ep('f'), '--publish', ep('p'), '--snapshot', ep('s'), '--id', id, '--seed', '7']);

let browser;
let daemon = start('daemon', daemonArgs);
let dashboard = start('dashboard', dashboardArgs);
const url = `http://127.0.0.1:${hport}/`;
try {
  await waitFor('the daemon metrics', async () => (await metrics(mport)).triangles >= 0);
  await waitFor('the dashboard page', async () => (await fetch(url)).ok);
  browser = await chromium.launch({ executablePath: chromiumPath,
    args: ['--no-sandbox', '--use-angle=swiftshader', '--enable-unsafe-swiftshader', '--ignore-gpu-blocklist'] });
  const errors = [];
  const open = async () => {
    const page = await browser.newPage({ viewport: { width: 1100, height: 720 } });
    page.on('pageerror', (e) => errors.push(e.message));
    await page.goto(url);
    await waitFor('the page\'s first full state', async () => (await pageState(page))?.ready);
    return page;
  };
  const page = await open();
  const first = await pageState(page);
  check(first.webgl, 'the page has a WebGL context');
  check((await page.evaluate(() => document.querySelector('canvas') !== null)), 'the page draws into a canvas');

  // Frames flow: the page follows them to the daemon's exact surface.
  const gw = gateway('gw1', 200, 'drift');
  check(await gw.exited === 0, 'the gateway sent its 200 frames') || console.log(logOf('gateway-gw1'));
  let { m, s } = await converged(page, mport, 'the page to hold the daemon\'s surface');
  check(s.triangles === m.triangles, `page triangles ${s.triangles} == daemon isostream_triangles ${m.triangles}`);
  check(s.bricks === m.bricks, `page bricks ${s.bricks} == daemon isostream_bricks ${m.bricks}`);
  await waitFor('the daemon panel', async () => (await pageState(page)).daemon?.frames_accepted >= 200);
  check((await pageState(page)).daemon.reachable, 'the status panel reads the daemon\'s /metrics');

  // One frame more (the whole grid, another field state): on the page
  // within a second of the daemon sending it.
  const before = await pageState(page);
  const one = gateway('gw2', 1, 'pulse', 48);
  check(await one.exited === 0, 'one more frame sent');
  const after = await waitFor('the frame\'s bricks on the page', async () => {
    const st = await pageState(page);
    return st.brickMessages > before.brickMessages && st;
  }, 5000);
  check(after.lastLagMs !== null && after.lastLagMs < 1000, `daemon-to-page lag ${after.lastLagMs} ms < 1000 ms`);
  await converged(page, mport, 'the page to converge after the frame');

  // Two pages at once.
  const page2 = await open();
  ({ m } = await converged(page2, mport, 'the second page to hold the surface'));
  check((await pageState(page2)).triangles === m.triangles && (await pageState(page)).triangles === m.triangles,
    `both pages hold ${m.triangles} triangles`);

  // The slider (the dashboard runs with --control): a new epoch on both pages.
  const epochBefore = (await pageState(page)).epoch;
  await page.locator('#iso').fill('0.25');
  await waitFor('the new epoch on the page', async () => { const st = await pageState(page); return st.ready && st.epoch !== epochBefore; });
  ({ m } = await converged(page, mport, 'the page to show the new surface'));
  check((await pageState(page)).lastControl?.ok === true, 'the slider\'s Control was accepted');
  check(String(m.epoch) !== '0' && (await pageState(page)).epoch !== epochBefore, 'the slider started a new epoch');
  await converged(page2, mport, 'the second page to follow the new epoch');
  reached('the second page follows the new epoch');

  // The screenshot shows a shaded surface.
  await sleep(500);
  await page.screenshot({ path: shotPath });
  const png = pngStats(shotPath);
  check(png.foreground > 0.05 && png.colours > 100,
    `screenshot ${shotPath}: ${(png.foreground * 100).toFixed(1)} % foreground, ${png.colours} colours`);
  check((await page.evaluate(() => document.getElementById('s-ws').textContent)) === 'connected', 'the page says connected');

  // The daemon dies and comes back (no state store: a new epoch).
  const epochLive = (await pageState(page)).epoch;
  daemon.kill('SIGKILL');
  await daemon.exited;
  await waitFor('the page to show the daemon down', async () => (await pageState(page)).daemonUp === false, 10000);
  reached('the page shows the daemon not answering');
  daemon = start('daemon', daemonArgs);
  await waitFor('the page to recover the restarted daemon', async () => { const st = await pageState(page); return st.ready && st.epoch !== epochLive; }, 20000);
  ({ m } = await converged(page, mport, 'the page to hold the restarted daemon\'s surface'));
  reached(`the page recovered the restarted daemon (${m.triangles} triangles)`);

  // The dashboard itself restarts: the page reconnects by itself.
  dashboard.kill('SIGTERM');
  check(await dashboard.exited === 0, 'the dashboard stops cleanly on SIGTERM');
  await waitFor('the page to notice', async () => !(await pageState(page)).connected, 5000);
  dashboard = start('dashboard', dashboardArgs);
  await waitFor('the page to reconnect', async () => { const st = await pageState(page); return st.connected && st.ready && st.reconnects > 0; }, 20000);
  await converged(page, mport, 'the reconnected page to hold the surface');
  reached('the page reconnected to the restarted dashboard');
  check(errors.length === 0, `no page errors${errors.length ? ': ' + errors.join('; ') : ''}`);
} catch (e) {
  check(false, e.message);
  for (const n of ['daemon', 'dashboard']) console.log(`--- ${n} log ---\n${logOf(n).slice(-3000)}`);
} finally {
  if (browser) await browser.close();
  for (const p of procs) p.kill('SIGKILL');
}
if (failures === 0) fs.rmSync(tmp, { recursive: true, force: true });
else console.log(`logs kept in ${tmp}`);
console.log(failures ? `${failures} check(s) failed` : 'all dashboard checks passed');
process.exit(failures ? 1 : 0);
