/* anatoface landmark picker: place the prototype's landmarks on a scan by clicking (three.js, global THREE).
 * window.__anatoface_picker is the scripting/testing interface (see anatoface.viewer.picker). */
(function () {
  'use strict';
  const errors = [];
  const api = { ready: false, errors };
  window.__anatoface_picker = api;
  window.addEventListener('error', (e) => errors.push(String(e.message || e)));

  const data = JSON.parse(document.getElementById('anatoface-data').textContent);
  const names = data.names;
  const defs = data.definitions;
  const scale = data.file_scale || 1;
  // positions in mm (page frame); status per name: 'placed' (by the user or the start file), 'guess'
  const pos = {};
  const state = {};
  for (const [k, p] of Object.entries(data.guesses || {})) { pos[k] = p.slice(); state[k] = 'guess'; }
  // detected on the scan's image (anatoface.detect): guesses with their own colour
  for (const [k, p] of Object.entries(data.detected || {})) { pos[k] = p.slice(); state[k] = 'detected'; }
  for (const [k, p] of Object.entries(data.placed || {})) { pos[k] = p.slice(); state[k] = 'placed'; }

  const C = window.AnatofaceCommon;
  const { geometry, el } = C;

  // ------------------------------------------------------------------ scene
  const S0 = C.stage(data.frame);
  const { canvas, scene, camera, centre, fwd, up, right, R } = S0;
  const render = S0.render;
  const resize = S0.resize;
  const views = {
    front: () => fwd.clone(),
    right: () => right.clone().negate(),
    left: () => right.clone(),
    below: () => fwd.clone().add(up.clone().multiplyScalar(-0.9)).normalize(),
  };
  function setView(name) {
    S0.place(centre, (views[name] || views.front)(), 1.15 * R / Math.tan((camera.fov * Math.PI) / 360));
  }
  api.view = setView;

  // scan ---------------------------------------------------------------
  let texturePending = false;
  const raycaster = new THREE.Raycaster();
  const sc = C.scanObject(data.scan, R, { errors, onSettled: () => { texturePending = false; finish(); } });
  const scanObj = sc.obj;
  texturePending = sc.pending;
  if (data.scan.points) raycaster.params.Points.threshold = Math.max(0.5, R / 200);
  scene.add(scanObj);

  // markers ------------------------------------------------------------
  const COLORS = { placed: 0x2ee86b, guess: 0xffa31a, detected: 0xd070ff, selected: 0x00e5ff };
  const markerGeo = new THREE.SphereGeometry(R * 0.012, 16, 12);
  const markers = {};
  function marker(name) {
    if (!markers[name]) {
      const m = new THREE.Mesh(markerGeo, new THREE.MeshBasicMaterial({ depthTest: false, transparent: true,
        opacity: 0.9 }));
      m.renderOrder = 10;
      scene.add(m);
      markers[name] = m;
    }
    return markers[name];
  }
  let selected = null;
  function refresh() {
    for (const n of names) {
      const has = pos[n] !== undefined;
      if (has) {
        const m = marker(n);
        m.position.set(...pos[n]);
        m.material.color.setHex(n === selected ? COLORS.selected : COLORS[state[n]]);
        m.scale.setScalar(n === selected ? 1.5 : 1);
        m.visible = true;
      } else if (markers[n]) markers[n].visible = false;
      const row = document.getElementById('lm-' + n);
      if (row) {
        row.className = (n === selected ? 'sel ' : '') + (has ? state[n] : 'missing');
        row.querySelector('.st').textContent = has ? (state[n] === 'placed' ? 'placed' : state[n]) : '—';
      }
    }
    const done = names.filter((n) => state[n] === 'placed').length;
    const guessed = names.filter((n) => state[n] === 'guess').length;
    const detected = names.filter((n) => state[n] === 'detected').length;
    counter.textContent = `${done} of ${names.length} placed` + (detected ? `, ${detected} detected` : '') +
      (guessed ? `, ${guessed} guessed` : '');
    defBox.textContent = selected ? `${selected}: ${defs[selected] || ''}` : 'all landmarks are placed';
    showReference(selected);
    render();
  }

  // ------------------------------------------------------------------ panel
  const panel = document.getElementById('panel');
  panel.append(el('h1', {}, 'Landmarks: ' + data.title));
  panel.append(el('p', { class: 'summary' }, 'Select a landmark, then click its place on the scan; the next ' +
    'one is selected. Orange markers are guesses, violet ones were detected on the scan\'s image: click to ' +
    'confirm or move them. _R / _L are the subject\'s ' +
    'right / left. Delete removes the selected one.'));
  const counter = el('p', { class: 'summary', id: 'counter' });
  const defBox = el('p', { class: 'definition', id: 'definition' });
  panel.append(counter, defBox);
  const refCanvas = el('canvas', { id: 'reference', width: 280, height: 210,
    style: 'width:100%;max-width:280px;height:auto;border-radius:3px;background:#111317' });
  if (data.reference) panel.append(refCanvas);
  const buttons = el('div', { class: 'buttons' });
  for (const v of Object.keys(views)) buttons.append(el('button', { onclick: () => setView(v) }, v));
  buttons.append(el('button', { onclick: () => confirmGuesses() }, 'accept guesses'));
  buttons.append(el('button', { onclick: () => download(), id: 'download' }, 'download landmarks.json'));
  buttons.append(el('button', { onclick: () => downloadSlicer(), id: 'download-slicer',
    title: '3D Slicer point list, in the scan file\'s coordinates (' + (data.space || 'LPS') + ')' },
    'download for 3D Slicer (.mrk.json)'));
  panel.append(buttons);
  const list = el('table', { class: 'landmarks' });
  for (const n of names) {
    const tr = el('tr', { id: 'lm-' + n, onclick: () => select(n) }, el('th', {}, n), el('td', { class: 'st' }, ''));
    tr.style.cursor = 'pointer';
    list.append(tr);
  }
  panel.append(list);
  const style = document.createElement('style');
  style.textContent = 'table.landmarks tr.sel th{color:#00e5ff;font-weight:600}' +
    'table.landmarks tr.placed td{color:#2ee86b}table.landmarks tr.guess td{color:#ffa31a}' +
    'table.landmarks tr.detected td{color:#d070ff}' +
    'table.landmarks tr.missing td{color:#8a909b}.definition{min-height:2.6em;color:#e6e8ec}';
  document.head.append(style);

  // where-is-it inset: the prototype with the selected landmark, seen from that landmark's side
  let showReference = () => {};
  if (data.reference) {
    const Q = data.reference;
    const rr = new THREE.WebGLRenderer({ canvas: refCanvas, antialias: true, preserveDrawingBuffer: true });
    rr.setClearColor(0x111317, 1);
    const rs = new THREE.Scene();
    const rc = new THREE.PerspectiveCamera(26, 280 / 210, 10, 5000);
    rs.add(rc);
    rs.add(new THREE.HemisphereLight(0xffffff, 0x404048, 1.2));
    const rl = new THREE.DirectionalLight(0xffffff, 1.4);
    rl.position.set(0.3, 0.5, 1.0);
    rc.add(rl); rc.add(rl.target); rl.target.position.set(0, 0, -1);
    const rg = geometry(Q);
    rg.computeVertexNormals();
    rs.add(new THREE.Mesh(rg, new THREE.MeshStandardMaterial({ color: 0xd9b8a0, roughness: 0.8, metalness: 0 })));
    const rm = new THREE.Mesh(new THREE.SphereGeometry(3.2, 16, 12),
      new THREE.MeshBasicMaterial({ color: COLORS.selected, depthTest: false, transparent: true }));
    rm.renderOrder = 10;
    rs.add(rm);
    showReference = (name) => {
      const p = name && Q.landmarks[name];
      rm.visible = !!p;
      const look = new THREE.Vector3(0, -20, 20);
      let dir = new THREE.Vector3(0, 0, 1);
      if (p) {
        const side = /_R$/.test(name) ? -1 : (/_L$/.test(name) ? 1 : 0);
        const far = /^(zygion|gonion|exocanthion)/.test(name);
        if (side) dir = new THREE.Vector3(side * (far ? 0.75 : 0.42), 0, far ? 0.66 : 0.91);
        else if (name === 'gnathion' || name === 'sublabiale') dir = new THREE.Vector3(0.45, -0.35, 0.82);
        else if (name !== 'labiale_superius' && name !== 'labiale_inferius') dir = new THREE.Vector3(0.5, 0, 0.87);
        rm.position.set(...p);
        look.set(p[0] * 0.6, p[1] * 0.7 - 8, p[2] * 0.6);
      }
      rc.position.copy(look).add(dir.normalize().multiplyScalar(p ? 400 : 560));
      rc.up.set(0, 1, 0);
      rc.lookAt(look);
      rr.render(rs, rc);
    };
  }

  function nextOpen(after) {
    const start = Math.max(0, names.indexOf(after) + 1);
    for (let k = 0; k < names.length; k++) {
      const n = names[(start + k) % names.length];
      if (state[n] !== 'placed') return n;
    }
    return null;
  }
  function select(name) {
    if (name !== null && !names.includes(name)) throw new Error('unknown landmark ' + name);
    selected = name;
    refresh();
    return selected;
  }
  function place(name, p) {
    pos[name] = [p.x, p.y, p.z];
    state[name] = 'placed';
    select(nextOpen(name));
  }
  function remove(name) {
    delete pos[name]; delete state[name];
    refresh();
  }
  function confirmGuesses() {
    for (const n of names) if (state[n] === 'guess' || state[n] === 'detected') state[n] = 'placed';
    select(nextOpen(selected));
  }
  // scan-file units, rounded to 1 µm
  function exported() {
    const out = {};
    for (const n of names) {
      if (pos[n] !== undefined) out[n] = pos[n].map((c) => Math.round((c / scale) * 1e6) / 1e6);
    }
    return out;
  }
  const json = () => JSON.stringify(exported(), null, 1) + '\n';
  // a 3D Slicer point list: the positions as in the scan file, in the coordinate system it declares
  function slicer() {
    const out = exported();
    const points = Object.keys(out).map((n, i) => ({ id: String(i + 1), label: n, position: out[n],
      positionStatus: 'defined' }));
    return JSON.stringify({ '@schema': data.slicer_schema, markups: [{ type: 'Fiducial',
      coordinateSystem: data.space || 'LPS', coordinateUnits: 'mm', controlPoints: points }] }, null, 1) + '\n';
  }
  function save(text, name) {
    const a = el('a', { href: URL.createObjectURL(new Blob([text], { type: 'application/json' })), download: name });
    document.body.append(a); a.click(); a.remove();
  }
  const download = () => save(json(), 'landmarks.json');
  const downloadSlicer = () => save(slicer(), 'landmarks.mrk.json');

  // picking --------------------------------------------------------------
  function pickAt(x, y) {  // canvas coordinates in [0, 1], origin top left
    raycaster.setFromCamera(new THREE.Vector2(2 * x - 1, 1 - 2 * y), camera);
    const hit = raycaster.intersectObject(scanObj, true)[0];
    if (!hit || selected === null) return null;
    place(selected, hit.point);
    return [hit.point.x, hit.point.y, hit.point.z];
  }
  let down = null;
  canvas.addEventListener('pointerdown', (e) => { down = [e.clientX, e.clientY, e.button]; });
  canvas.addEventListener('pointerup', (e) => {
    if (!down || down[2] !== 0 || Math.hypot(e.clientX - down[0], e.clientY - down[1]) > 4) { down = null; return; }
    down = null;
    const r = canvas.getBoundingClientRect();
    pickAt((e.clientX - r.left) / r.width, (e.clientY - r.top) / r.height);
  });
  window.addEventListener('keydown', (e) => {
    if ((e.key === 'Delete' || e.key === 'Backspace') && selected) remove(selected);
  });

  Object.assign(api, { select, pickAt, remove, landmarks: exported, json, slicer, render, confirmGuesses,
    selected: () => selected });
  window.addEventListener('resize', resize);
  resize();
  setView('front');
  select(data.select || nextOpen(null));
  function finish() {
    if (texturePending) return;
    render();
    requestAnimationFrame(() => { render(); api.ready = true; document.body.dataset.ready = '1'; });
  }
  finish();
})();
