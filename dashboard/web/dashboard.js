// dashboard.js: the isostream dashboard page. One WebSocket to the
// dashboard server (/ws) brings a full state (JSON "state", one binary
// message per brick, JSON "ready"), then deltas: each binary brick message
// replaces that brick's mesh in place. The binary layout is in
// docs/PROTOCOL.md ("Browser dashboard") and dashboard/include/isostream/dashboard/brick_wire.hpp;
// the typed arrays below are views into the received buffer, not copies.
// The page reconnects by itself when the socket closes.
'use strict';

(function () {
  const MAGIC = 0x4B495242, HEADER = 64, REMOVED = 1, HAS_FLAGS = 2, INFERRED = 1;
  const COLOR_MEASURED = [0.73, 0.78, 0.83], COLOR_INFERRED = [0.94, 0.63, 0.25], COLOR_NO_NORMAL = [1.0, 0.19, 0.75];

  // What the page holds, for people and for tests (window.isostream).
  const state = {
    connected: false, ready: false, webgl: false, epoch: '0', seq: 0, bricks: 0, triangles: 0,
    brickMessages: 0, fullStates: 0, lastLagMs: null, lastUpdate: 0, control: false, grid: null,
    status: null, daemon: null, lastControl: null, reconnects: 0,
  };
  window.isostream = state;
  const $ = (id) => document.getElementById(id);

  // --- three.js scene --------------------------------------------------------
  const view = $('view');
  let renderer = null;
  try {
    renderer = new THREE.WebGLRenderer({ antialias: true, preserveDrawingBuffer: true });
    state.webgl = !!renderer.getContext();
  } catch (e) {
    $('message').textContent = 'WebGL is not available in this browser: ' + e.message;
  }
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x1d2329);
  const camera = new THREE.PerspectiveCamera(35, 1, 0.01, 1e6);
  scene.add(new THREE.HemisphereLight(0xdde8f0, 0x303840, 0.45));
  const sun = new THREE.DirectionalLight(0xffffff, 0.6);
  // A headlight: it moves with the camera and shines along the view, a
  // little from above, so the side in view is the lit side.
  camera.add(sun);
  sun.position.set(0.3, 0.5, 0);
  const sunTarget = new THREE.Object3D();
  sunTarget.position.set(0, 0, -1);
  camera.add(sunTarget);
  sun.target = sunTarget;
  scene.add(camera);
  const material = new THREE.MeshPhongMaterial({ vertexColors: THREE.VertexColors, side: THREE.DoubleSide, shininess: 30 });
  const bricks = new Map();  // "x,y,z" -> THREE.Mesh
  let box = null, controls = null;
  if (renderer) {
    renderer.setPixelRatio(window.devicePixelRatio || 1);
    view.appendChild(renderer.domElement);
    controls = new THREE.OrbitControls(camera, renderer.domElement);
    controls.enableDamping = true;
  }

  function resize() {
    const w = view.clientWidth || 800, h = view.clientHeight || 600;
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    if (renderer) renderer.setSize(w, h);
  }
  window.addEventListener('resize', resize);
  resize();

  function clearBricks() {
    for (const m of bricks.values()) { scene.remove(m); m.geometry.dispose(); }
    bricks.clear();
    state.triangles = 0;
  }

  // The grid's bounding box, and the camera fitted to it when the grid changes.
  let fittedFor = '';
  function showGrid(grid) {
    if (!grid) return;
    const lo = new THREE.Vector3(...grid.origin);
    const hi = new THREE.Vector3(grid.origin[0] + (grid.dims[0] - 1) * grid.spacing[0],
                                 grid.origin[1] + (grid.dims[1] - 1) * grid.spacing[1],
                                 grid.origin[2] + (grid.dims[2] - 1) * grid.spacing[2]);
    if (box) scene.remove(box);
    box = new THREE.Box3Helper(new THREE.Box3(lo, hi), 0x6a7a8a);
    scene.add(box);
    const key = JSON.stringify([grid.dims, grid.spacing, grid.origin]);
    if (key === fittedFor) return;
    fittedFor = key;
    const center = lo.clone().add(hi).multiplyScalar(0.5), size = hi.clone().sub(lo).length();
    camera.near = size / 1000;
    camera.far = size * 20;
    camera.position.copy(center).add(new THREE.Vector3(0.9, 0.6, 1.3).normalize().multiplyScalar(size * 1.5));
    camera.updateProjectionMatrix();
    if (controls) { controls.target.copy(center); controls.update(); }
  }

  function applyBrick(buf) {
    const dv = new DataView(buf);
    if (buf.byteLength < HEADER || dv.getUint32(0, true) !== MAGIC || dv.getUint16(4, true) !== 1) return;
    const flags = dv.getUint16(6, true);
    const key = dv.getInt32(8, true) + ',' + dv.getInt32(12, true) + ',' + dv.getInt32(16, true);
    const v = dv.getUint32(20, true), t = dv.getUint32(24, true);
    const sentMs = dv.getFloat64(40, true);
    const old = bricks.get(key);
    if (old) { scene.remove(old); old.geometry.dispose(); state.triangles -= old.userData.triangles; bricks.delete(key); }
    state.brickMessages++;
    if (sentMs > 0) { state.lastLagMs = Math.max(0, Date.now() - sentMs); state.lastUpdate = Date.now(); }
    if (flags & REMOVED || t === 0) { state.bricks = bricks.size; return; }
    if (buf.byteLength < HEADER + v * 24 + t * 12 + (flags & HAS_FLAGS ? v : 0)) return;
    const positions = new Float32Array(buf, HEADER, 3 * v);
    const normals = new Float32Array(buf, HEADER + 12 * v, 3 * v);
    const indices = new Uint32Array(buf, HEADER + 24 * v, 3 * t);
    const vflags = flags & HAS_FLAGS ? new Uint8Array(buf, HEADER + 24 * v + 12 * t, v) : null;
    // The published normals follow the gradient (towards higher values);
    // which side that is depends on the field. Two-sided lighting needs them
    // on the side of the triangles' winding, so flip them where they are not.
    let agree = 0;
    for (let k = 0; k < Math.min(t, 256); k++) {
      const a = 3 * indices[3 * k], b = 3 * indices[3 * k + 1], c = 3 * indices[3 * k + 2];
      const ux = positions[b] - positions[a], uy = positions[b + 1] - positions[a + 1], uz = positions[b + 2] - positions[a + 2];
      const wx = positions[c] - positions[a], wy = positions[c + 1] - positions[a + 1], wz = positions[c + 2] - positions[a + 2];
      const fx = uy * wz - uz * wy, fy = uz * wx - ux * wz, fz = ux * wy - uy * wx;
      agree += fx * (normals[a] + normals[b] + normals[c]) + fy * (normals[a + 1] + normals[b + 1] + normals[c + 1]) +
               fz * (normals[a + 2] + normals[b + 2] + normals[c + 2]);
    }
    if (agree < 0) for (let i = 0; i < 3 * v; i++) normals[i] = -normals[i];
    const colors = new Float32Array(3 * v);
    for (let i = 0; i < v; i++) {
      const nx = normals[3 * i], ny = normals[3 * i + 1], nz = normals[3 * i + 2];
      const c = nx === 0 && ny === 0 && nz === 0 ? COLOR_NO_NORMAL : vflags && (vflags[i] & INFERRED) ? COLOR_INFERRED : COLOR_MEASURED;
      colors[3 * i] = c[0]; colors[3 * i + 1] = c[1]; colors[3 * i + 2] = c[2];
    }
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.BufferAttribute(positions, 3));
    g.setAttribute('normal', new THREE.BufferAttribute(normals, 3));
    g.setAttribute('color', new THREE.BufferAttribute(colors, 3));
    g.setIndex(new THREE.BufferAttribute(indices, 1));
    g.computeBoundingSphere();
    const mesh = new THREE.Mesh(g, material);
    mesh.userData.triangles = t;
    scene.add(mesh);
    bricks.set(key, mesh);
    state.triangles += t;
    state.bricks = bricks.size;
  }

  // --- status panel ------------------------------------------------------------
  const fmt = (x, d = 0) => (x === null || x === undefined || Number.isNaN(x) ? '–' : Number(x).toFixed(d));
  function showWs(text, cls) { const e = $('s-ws'); e.textContent = text; e.className = cls; }
  function showStatus() {
    const s = state.status || {}, d = state.daemon;
    $('s-epoch').textContent = state.epoch;
    $('s-seq').textContent = state.seq + (s.daemon_seq > state.seq ? ' (daemon ' + s.daemon_seq + ')' : '');
    $('s-bricks').textContent = state.bricks;
    $('s-triangles').textContent = state.triangles;
    $('s-dps').textContent = fmt(s.deltas_per_s, 1);
    $('s-lag').textContent = state.lastLagMs === null ? '–' : fmt(state.lastLagMs, 0) + ' ms';
    $('s-resyncs').textContent = fmt(s.resyncs);
    $('s-refused').textContent = fmt(s.refused) + ' / ' + fmt(s.bad_requests);
    if (s.shards) {
      // Cluster mode: each shard's state, and whether a Control is still switching them.
      $('r-shards').hidden = false;
      $('s-shards').textContent = s.shards.map(x => x.shard + ': ' + (x.connected ? 'seq ' + x.seq : 'down') +
        (x.takeovers ? ' (taken over)' : '')).join(' · ') + (s.settled === false ? ' · switching to a new epoch' : '');
    }
    const daemonUp = s.connected === undefined ? null : s.connected;
    $('s-daemon').textContent = daemonUp === null ? '–' : daemonUp ? 'following' : 'not answering';
    $('s-daemon').className = daemonUp ? 'state-connected' : 'state-down';
    if (d && d.reachable) {
      $('s-fps').textContent = fmt(d.frames_per_s, 1);
      const reasons = Object.entries(d.rejected || {}).map(([k, n]) => k + ' ' + n).join(', ');
      $('s-rejected').textContent = reasons ? reasons + ' (' + fmt(d.rejected_per_s, 1) + '/s)' : 'none';
      $('s-inferred').textContent = fmt(d.held_samples) + ' / ' + fmt(d.estimated_samples);
    } else if (d) {
      $('s-fps').textContent = 'metrics unreachable';
    }
  }

  // --- controls ----------------------------------------------------------------
  const iso = $('iso'), est = $('estimator');
  let socket = null;
  function setControls(st) {
    const g = st.grid;
    if (!g) return;
    if (est.options.length === 0)
      for (const name of st.estimators || []) { const o = document.createElement('option'); o.value = o.textContent = name; est.appendChild(o); }
    est.value = g.estimator;
    const span = Math.max(1, Math.abs(g.isovalue));
    iso.min = g.isovalue - span; iso.max = g.isovalue + span; iso.step = span / 500;
    iso.value = g.isovalue;
    $('iso-value').textContent = Number(g.isovalue).toPrecision(4);
    iso.disabled = est.disabled = !st.control;
    iso.title = est.title = st.control ? '' : 'read-only: the dashboard was started without --control';
  }
  function sendControl(change) {
    if (!socket || socket.readyState !== WebSocket.OPEN) return;
    socket.send(JSON.stringify(Object.assign({ type: 'control' }, change)));
    $('message').textContent = 'asking the daemon…';
  }
  iso.addEventListener('input', () => { $('iso-value').textContent = Number(iso.value).toPrecision(4); });
  iso.addEventListener('change', () => sendControl({ isovalue: Number(iso.value) }));
  est.addEventListener('change', () => sendControl({ estimator: est.value }));
  state.setIsovalue = (x) => sendControl({ isovalue: Number(x) });
  state.setEstimator = (name) => sendControl({ estimator: name });
  state.screenshot = () => (renderer ? renderer.domElement.toDataURL('image/png') : null);
  $('shot').addEventListener('click', () => {
    const url = state.screenshot();
    if (!url) return;
    const a = document.createElement('a');
    a.href = url;
    a.download = 'isostream-' + new Date().toISOString().replace(/[:.]/g, '-') + '.png';
    a.click();
  });

  // --- the socket ----------------------------------------------------------------
  let backoff = 250;
  function connect() {
    const url = (location.protocol === 'https:' ? 'wss://' : 'ws://') + location.host + '/ws';
    socket = new WebSocket(url);
    socket.binaryType = 'arraybuffer';
    showWs('connecting', 'state-waiting');
    socket.onopen = () => { state.connected = true; backoff = 250; showWs('connected', 'state-connected'); };
    socket.onclose = () => {
      state.connected = false; state.ready = false;
      showWs('reconnecting', 'state-down');
      state.reconnects++;
      setTimeout(connect, backoff);
      backoff = Math.min(5000, backoff * 2);
    };
    socket.onmessage = (ev) => {
      if (ev.data instanceof ArrayBuffer) { applyBrick(ev.data); return; }
      let m;
      try { m = JSON.parse(ev.data); } catch (e) { return; }
      if (m.type === 'state') {
        clearBricks();
        state.ready = false;
        state.fullStates++;
        state.epoch = m.epoch; state.seq = m.seq; state.grid = m.grid || null; state.control = !!m.control;
        showGrid(m.grid);
        setControls(m);
      } else if (m.type === 'ready') {
        state.ready = true;
      } else if (m.type === 'status') {
        state.status = m;
        if (m.epoch === state.epoch) state.seq = Math.max(state.seq, m.seq);
      } else if (m.type === 'daemon') {
        state.daemon = m;
      } else if (m.type === 'control_result') {
        state.lastControl = m;
        $('message').textContent = (m.ok ? '' : 'refused: ') + m.message;
      }
    };
  }
  connect();

  function frame() {
    requestAnimationFrame(frame);
    if (controls) controls.update();
    if (renderer) renderer.render(scene, camera);
  }
  requestAnimationFrame(frame);
  setInterval(showStatus, 250);
})();
