/* anatoface viewer: draws the data block of the page with three.js (global THREE).
 * Layers: scan, skin (distance colours, holes), landmarks, residuals, skull, muscles.
 * window.__anatoface is the scripting/testing interface (see anatoface.viewer.html). */
(function () {
  'use strict';
  const errors = [];
  const api = {
    ready: false, errors,
    layers: () => Object.keys(layers),
    state: () => Object.fromEntries(Object.entries(layers).map(([k, l]) => [k, l.on])),
  };
  window.__anatoface = api;
  window.addEventListener('error', (e) => errors.push(String(e.message || e)));

  const data = JSON.parse(document.getElementById('anatoface-data').textContent);

  const C = window.AnatofaceCommon;
  const { bytes, f32, srgbToLinear, el } = C;
  const meshGeometry = C.geometry;
  const hexLinear = (h) => { const c = new THREE.Color(h); return [c.r, c.g, c.b]; };  // Color() linearises

  // ------------------------------------------------------------------ scene
  const S0 = C.stage(data.frame);
  const { view, scene, camera, controls, centre, fwd, up, right, R } = S0;
  const render = S0.render;
  const requestRender = S0.requestRender;
  const resize = S0.resize;

  const views = {
    front: () => fwd.clone(),
    right: () => right.clone().negate(),   // subject's right side (-x)
    left: () => right.clone(),
    three_quarter: () => fwd.clone().add(right.clone().multiplyScalar(-0.8)).normalize(),
  };
  function setView(name) {
    const dir = (views[name] || views.front)();
    const dist = (sideBySide ? 1.4 : 1.15) * R / Math.tan((camera.fov * Math.PI) / 360);
    const tgt = centre.clone();
    if (sideBySide) tgt.add(right.clone().multiplyScalar(offsetAmount() / 2));
    controls.target.copy(tgt);
    camera.position.copy(tgt).add(dir.multiplyScalar(dist));
    camera.up.copy(up);
    camera.lookAt(tgt);
    controls.update();
    render();
  }

  // ------------------------------------------------------------------ layers
  const layers = {};
  function addLayer(name, label, objects, on, group) {
    layers[name] = { name, label, objects, on, group };
    objects.forEach((o) => { o.visible = on; });
  }
  function toggle(name, on) {
    const l = layers[name];
    if (!l) throw new Error('no layer ' + name + ' (have ' + Object.keys(layers).join(', ') + ')');
    l.on = on === undefined ? !l.on : !!on;
    l.objects.forEach((o) => { o.visible = l.on; });
    if (l.onchange) l.onchange(l.on);
    const box = document.getElementById('layer-' + name);
    if (box) box.checked = l.on;
    render();
    return l.on;
  }
  api.toggle = toggle;

  // skin ---------------------------------------------------------------
  const S = data.skin;
  const skinGeom = meshGeometry(S);
  skinGeom.computeVertexNormals();
  const nSkin = S.n;
  const status = bytes(S.status);
  const dist = S.distance ? f32(S.distance) : null;
  const lutBytes = bytes(data.colormap.lut);
  const lut = new Float32Array(lutBytes.length);
  for (let i = 0; i < lutBytes.length; i++) lut[i] = srgbToLinear(lutBytes[i] / 255);
  const nLut = lutBytes.length / 3;
  const skinColors = new Float32Array(nSkin * 3);
  skinGeom.setAttribute('color', new THREE.BufferAttribute(skinColors, 3));
  const plain = hexLinear('#d9b8a0');
  const holeColor = hexLinear('#d88fc8');
  let vmax = data.colormap.max_mm;
  function colourSkin() {
    const useDist = dist && layers.error_colours && layers.error_colours.on;
    const holes = layers.holes && layers.holes.on;
    for (let i = 0; i < nSkin; i++) {
      let c = plain;
      if (holes && status[i] === 0) c = holeColor;
      else if (useDist && dist[i] >= 0) {
        const t = Math.min(1, Math.max(0, dist[i] / vmax));
        const j = Math.round(t * (nLut - 1)) * 3;
        skinColors[3 * i] = lut[j]; skinColors[3 * i + 1] = lut[j + 1]; skinColors[3 * i + 2] = lut[j + 2];
        continue;
      }
      skinColors[3 * i] = c[0]; skinColors[3 * i + 1] = c[1]; skinColors[3 * i + 2] = c[2];
    }
    skinGeom.attributes.color.needsUpdate = true;
    drawColorbar();
  }
  const skinMat = new THREE.MeshStandardMaterial({
    vertexColors: true, roughness: 0.75, metalness: 0.0, side: THREE.DoubleSide,
    transparent: false, opacity: 1.0,
  });
  const skin = new THREE.Mesh(skinGeom, skinMat);
  skin.renderOrder = 1;
  const morphs = S.morph || [];
  if (morphs.length) {
    skinGeom.morphAttributes.position = morphs.map((m) => new THREE.BufferAttribute(f32(m.delta), 3));
    skinGeom.morphTargetsRelative = true;
    skin.updateMorphTargets();
  }
  scene.add(skin);
  addLayer('skin', 'Fitted skin', [skin], true, 'Layers');

  // scan ---------------------------------------------------------------
  const scanGroup = new THREE.Group();
  scene.add(scanGroup);
  let scanMat = null;
  let seamMat = null;
  let texturePending = false;
  const D = data.scan;
  if (D) {
    const sc = C.scanObject(D, R, {
      points: { transparent: true, opacity: 0.7 },
      material: { transparent: true, opacity: 0.55, depthWrite: false, polygonOffset: true, polygonOffsetFactor: -1,
        polygonOffsetUnits: -1 },
      renderOrder: D.points ? undefined : 2,
      errors,
      onSettled: () => { texturePending = false; finish(); },
    });
    const obj = sc.obj;
    scanMat = sc.material;
    seamMat = sc.seamMaterial;
    texturePending = sc.pending;
    scanGroup.add(obj);
    addLayer('scan', 'Scan', [obj], true, 'Layers');
  }

  if (dist) {
    addLayer('error_colours', 'Distance colours', [], true, 'Layers');
    layers.error_colours.onchange = colourSkin;
  }
  if (status.some((x) => x === 0)) {
    addLayer('holes', 'Interpolated / holes', [], true, 'Layers');
    layers.holes.onchange = colourSkin;
  }

  // skull --------------------------------------------------------------
  let skullMat = null;
  if (data.skull) {
    const g = meshGeometry(data.skull);
    g.computeVertexNormals();
    skullMat = new THREE.MeshStandardMaterial({ color: 0xeee3c8, roughness: 0.9, metalness: 0,
      transparent: true, opacity: 1.0 });
    const m = new THREE.Mesh(g, skullMat);
    scene.add(m);
    addLayer('skull', 'Skull', [m], false, 'Anatomy');
  }

  // muscles ------------------------------------------------------------
  const muscleStyle = {
    linear: { label: 'Linear muscles', color: '#ff3b3b', radius: 0.009 },
    sheet: { label: 'Sheet muscles', color: '#9b7bff', radius: 0.005 },
    sphincter: { label: 'Sphincter muscles', color: '#5df05d', radius: 0.007 },
  };
  // each segment is a thin cylinder (WebGL lines are one pixel wide); x-ray: drawn over the skin
  function tubes(pos, radius, color) {
    const n = pos.length / 6;
    const geo = new THREE.CylinderGeometry(1, 1, 1, 8, 1, true);
    const mat = new THREE.MeshStandardMaterial({ color, roughness: 0.5, depthTest: false, transparent: true,
      opacity: 0.9 });
    const inst = new THREE.InstancedMesh(geo, mat, n);
    const a = new THREE.Vector3(), b = new THREE.Vector3(), d = new THREE.Vector3();
    const yAxis = new THREE.Vector3(0, 1, 0), q = new THREE.Quaternion(), s = new THREE.Vector3();
    const m4 = new THREE.Matrix4();
    for (let i = 0; i < n; i++) {
      a.fromArray(pos, 6 * i); b.fromArray(pos, 6 * i + 3);
      d.subVectors(b, a);
      const len = d.length();
      q.setFromUnitVectors(yAxis, len > 0 ? d.multiplyScalar(1 / len) : yAxis);
      s.set(radius, Math.max(len, 1e-6), radius);
      m4.compose(a.clone().add(b).multiplyScalar(0.5), q, s);
      inst.setMatrixAt(i, m4);
    }
    inst.instanceMatrix.needsUpdate = true;
    inst.computeBoundingSphere();
    inst.renderOrder = 10;
    return inst;
  }
  for (const kind of data.muscle_kinds || []) {
    const M = data.muscles[kind];
    const st = muscleStyle[kind];
    const obj = tubes(f32(M.positions), R * st.radius, st.color);
    scene.add(obj);
    addLayer('muscles_' + kind, st.label + ' (' + M.names.length + ')', [obj], false, 'Anatomy');
    layers['muscles_' + kind].color = st.color;
  }

  // landmarks ----------------------------------------------------------
  const L = data.landmarks;
  let residualGeom = null;
  function spheres(points, color, parent) {
    const r = R * 0.012;
    const geo = new THREE.SphereGeometry(r, 16, 12);
    const mat = new THREE.MeshStandardMaterial({ color, roughness: 0.4, depthTest: false, transparent: true,
      opacity: 0.95 });
    const inst = new THREE.InstancedMesh(geo, mat, points.length);
    const m4 = new THREE.Matrix4();
    points.forEach((p, i) => { m4.makeTranslation(p[0], p[1], p[2]); inst.setMatrixAt(i, m4); });
    inst.instanceMatrix.needsUpdate = true;
    inst.renderOrder = 11;
    parent.add(inst);
    return inst;
  }
  if (L) {
    // landmarks detected on the scan's image (anatoface.detect) in their own colour, the picker's violet
    const detected = L.scan && L.detected ? L.scan.filter((p, i) => L.detected[i]) : [];
    const given = L.scan && L.detected ? L.scan.filter((p, i) => !L.detected[i]) : L.scan;
    if (given && given.length) {
      addLayer('landmarks_scan', 'Scan landmarks', [spheres(given, 0xff8c00, scanGroup)], true, 'Landmarks');
      layers.landmarks_scan.color = '#ff8c00';
    }
    if (detected.length) {
      addLayer('landmarks_detected', 'Detected landmarks (' + detected.length + ')',
        [spheres(detected, 0xd070ff, scanGroup)], true, 'Landmarks');
      layers.landmarks_detected.color = '#d070ff';
    }
    if (L.model) {
      addLayer('landmarks_model', 'Model landmarks', [spheres(L.model, 0x00e5ff, scene)], true, 'Landmarks');
      layers.landmarks_model.color = '#00e5ff';
    }
    if (L.scan && L.model && L.scan.length === L.model.length) {
      residualGeom = new THREE.BufferGeometry();
      residualGeom.setAttribute('position', new THREE.BufferAttribute(new Float32Array(L.scan.length * 6), 3));
      const lines = new THREE.LineSegments(residualGeom,
        new THREE.LineBasicMaterial({ color: 0xfff36b, depthTest: false, transparent: true }));
      lines.renderOrder = 12;
      scene.add(lines);
      addLayer('residuals', 'Residual lines', [lines], true, 'Landmarks');
      layers.residuals.color = '#fff36b';
    }
  }
  if (data.ibug68) {  // the fitted skin's iBUG-68 points (brows: where eyebrow hair is on a scan)
    addLayer('ibug68', 'iBUG-68 (model)', [spheres(data.ibug68, 0xc77dff, scene)], false, 'Landmarks');
    layers.ibug68.color = '#c77dff';
  }
  function updateResiduals() {
    if (!residualGeom) return;
    const a = residualGeom.attributes.position.array;
    const off = sideBySide ? right.clone().multiplyScalar(offsetAmount()) : new THREE.Vector3();
    L.scan.forEach((p, i) => {
      const q = L.model[i];
      a.set([p[0] + off.x, p[1] + off.y, p[2] + off.z, q[0], q[1], q[2]], 6 * i);
    });
    residualGeom.attributes.position.needsUpdate = true;
    residualGeom.computeBoundingSphere();
  }

  // side by side -------------------------------------------------------
  let sideBySide = false;
  function offsetAmount() {
    const pos = skinGeom.attributes.position.array;
    let lo = Infinity, hi = -Infinity;
    for (let i = 0; i < pos.length; i += 3) {
      const d = pos[i] * right.x + pos[i + 1] * right.y + pos[i + 2] * right.z;
      if (d < lo) lo = d; if (d > hi) hi = d;
    }
    return 1.1 * (hi - lo);
  }
  if (D) {
    addLayer('side_by_side', 'Scan beside the model', [], false, 'Layout');
    layers.side_by_side.onchange = (on) => {
      sideBySide = on;
      scanGroup.position.copy(on ? right.clone().multiplyScalar(offsetAmount()) : new THREE.Vector3());
      updateResiduals();
      setView('front');
    };
  }
  const wire = new THREE.Mesh(skinGeom, new THREE.MeshBasicMaterial({ color: 0x111111, wireframe: true,
    transparent: true, opacity: 0.25 }));
  scene.add(wire);
  addLayer('wireframe', 'Skin wireframe', [wire], false, 'Layout');

  // ------------------------------------------------------------------ panel
  const panel = document.getElementById('panel');
  function section(title, open = true) {
    const d = el('details', open ? { open: '' } : {}, el('summary', {}, title));
    panel.append(d);
    return d;
  }
  const num = (x) => String(+(+x).toPrecision(3));
  function slider(parent, label, min, max, step, value, oninput, id) {
    const out = el('span', { class: 'val' }, num(value));
    const inp = el('input', { type: 'range', min, max, step, value, id: id || '' });
    inp.addEventListener('input', () => { out.textContent = num(inp.value); oninput(parseFloat(inp.value)); });
    parent.append(el('label', { class: 'slider' }, el('span', { class: 'lab' }, label), inp, out));
    return inp;
  }
  function table(rows, cls) {
    const t = el('table', { class: cls || '' });
    rows.forEach((r) => t.append(el('tr', {}, el('th', {}, r[0]), el('td', {}, r[1]))));
    return t;
  }

  panel.append(el('h1', {}, data.title));
  if (S.distance_stats) {
    const st = S.distance_stats;
    panel.append(el('p', { class: 'summary' },
      `skin→scan distance (vertices with scan data): median ${st.median.toFixed(2)} mm, ` +
      `95th percentile ${st.p95.toFixed(2)} mm, max ${st.max.toFixed(2)} mm`));
  }
  const groups = {};
  for (const l of Object.values(layers)) {
    if (!groups[l.group]) groups[l.group] = section(l.group);
    const box = el('input', { type: 'checkbox', id: 'layer-' + l.name });
    box.checked = l.on;
    box.addEventListener('change', () => toggle(l.name, box.checked));
    const sw = l.color ? el('span', { class: 'swatch', style: 'background:' + l.color }) : '';
    groups[l.group].append(el('label', { class: 'layer' }, box, sw, l.label));
  }
  const look = section('Display');
  const opac = {};
  function setOpacity(name, v) {
    const mats = { scan: [scanMat, seamMat], skin: [skinMat], skull: [skullMat] }[name];
    if (!mats || !mats[0]) throw new Error('no opacity for ' + name);
    for (const mat of mats) {
      if (!mat) continue;
      mat.opacity = v;
      mat.transparent = v < 1;
      mat.depthWrite = v >= 1;
      mat.needsUpdate = true;
    }
    if (opac[name]) { opac[name].value = v; opac[name].nextSibling.textContent = num(v); }
    render();
  }
  api.setOpacity = setOpacity;
  if (scanMat) opac.scan = slider(look, 'Scan opacity', 0, 1, 0.05, scanMat.opacity, (v) => setOpacity('scan', v));
  opac.skin = slider(look, 'Skin opacity', 0, 1, 0.05, 1, (v) => setOpacity('skin', v));
  if (skullMat) opac.skull = slider(look, 'Skull opacity', 0, 1, 0.05, 1, (v) => setOpacity('skull', v));
  if (dist) {
    slider(look, 'Colour scale max (mm)', Math.max(0.1, vmax / 10), vmax * 4, vmax / 20, vmax,
      (v) => { vmax = v; colourSkin(); render(); }, 'vmax');
  }
  const vb = el('div', { class: 'buttons' });
  [['front', 'Front'], ['right', 'Right side'], ['left', 'Left side'], ['three_quarter', '¾']].forEach(([k, t]) =>
    vb.append(el('button', { onclick: () => setView(k) }, t)));
  look.append(vb);

  const weights = new Float32Array(morphs.length);
  function setMorph(name, w) {
    const i = morphs.findIndex((m) => m.name === name);
    if (i < 0) throw new Error('no morph target ' + name);
    weights[i] = w;
    skin.morphTargetInfluences[i] = w;
    const s = document.getElementById('morph-' + i);
    if (s) { s.value = w; s.nextSibling.textContent = num(w); }
    render();
  }
  api.setMorph = setMorph;
  api.morphs = () => morphs.map((m) => m.name);
  for (const [grp, title] of [['expression', 'Expressions'], ['muscle', 'Muscles']]) {
    const items = morphs.map((m, i) => [m, i]).filter(([m]) => m.group === grp);
    if (!items.length) continue;
    const sec = section(title + ' (' + items.length + ')', grp === 'expression');
    items.forEach(([m, i]) => slider(sec, m.name, 0, 1, 0.01, 0, (v) => setMorph(m.name, v), 'morph-' + i));
    sec.append(el('div', { class: 'buttons' }, el('button', { onclick: () => {
      items.forEach(([m]) => setMorph(m.name, 0));
    } }, 'Reset')));
  }

  if (L && L.residual_mm) {
    const sec = section('Landmark residuals (mm)', false);
    sec.append(table(L.names.map((n, i) => [L.detected && L.detected[i]
      ? n + ' (detected, confidence ' + L.confidence[i].toFixed(2) + ')' : n, L.residual_mm[i].toFixed(2)]),
    'numbers'));
  }
  if (data.report && data.report.length) section('Report').append(table(data.report, 'numbers'));
  if (data.meta && data.meta.length) section('Provenance', false).append(table(data.meta));

  // ------------------------------------------------------------------ colour bar
  function drawColorbar() {
    const cb = document.getElementById('colorbar');
    const useDist = dist && layers.error_colours && layers.error_colours.on;
    cb.innerHTML = '';
    if (useDist) {
      const stops = [];
      for (let i = 0; i < nLut; i += 15) {
        stops.push(`rgb(${lutBytes[3 * i]},${lutBytes[3 * i + 1]},${lutBytes[3 * i + 2]}) ${(100 * i / (nLut - 1)).toFixed(1)}%`);
      }
      const j = 3 * (nLut - 1);
      stops.push(`rgb(${lutBytes[j]},${lutBytes[j + 1]},${lutBytes[j + 2]}) 100%`);
      const fmt = (x) => (vmax < 2 ? x.toFixed(2) : x.toFixed(1));
      cb.append(el("div", { class: "cb-title" }, "distance to the scan"),
        el('div', { class: 'cb-bar', style: `background:linear-gradient(to right, ${stops.join(',')})` }),
        el('div', { class: 'cb-ticks' }, el('span', {}, '0'), el('span', {}, fmt(vmax / 2)),
          el('span', {}, '≥ ' + fmt(vmax) + ' mm')));
    }
    if (layers.holes && layers.holes.on && status.some((s) => s === 0)) {
      cb.append(el('div', { class: 'cb-hole' }, el('span', { class: 'swatch', style: 'background:#d88fc8' }),
        'interpolated (no scan data)'));
    }
    cb.style.display = cb.childNodes.length ? '' : 'none';
  }

  // ------------------------------------------------------------------ start
  colourSkin();
  updateResiduals();
  api.view = setView;
  api.render = render;
  api.camera = camera;
  // the side panel (and the mouse hint) shown or hidden; hidden, the 3-D view fills the window
  function setPanel(on) {
    document.body.classList.toggle('no-panel', !on);
    resize();  // at once (reading the view's size lays the page out), not at the next ResizeObserver call
  }
  api.panel = setPanel;
  new ResizeObserver(resize).observe(view);
  resize();
  setView('front');
  // initial state from the URL fragment, e.g. #side_by_side=1&opacity.scan=1&view=left&morph.smile=0.5&panel=0
  function applyHash(hash) {
    for (const part of (hash || '').replace(/^#/, '').split('&')) {
      if (!part) continue;
      const [k, raw] = part.split('=').map(decodeURIComponent);
      const v = raw === undefined ? '1' : raw;
      if (k === 'view') setView(v);
      else if (k === 'panel') setPanel(v === '1' || v === 'true' || v === 'on');
      else if (k.startsWith('opacity.')) setOpacity(k.slice(8), parseFloat(v));
      else if (k.startsWith('morph.')) setMorph(k.slice(6), parseFloat(v));
      else if (k in layers) toggle(k, v === '1' || v === 'true' || v === 'on');
      else console.warn('anatoface: unknown setting ' + k);
    }
  }
  api.apply = applyHash;
  function finish() {
    if (texturePending) return;
    try { applyHash(window.location.hash); } catch (e) { console.warn('anatoface: ' + e.message); }
    render();
    requestAnimationFrame(() => { render(); api.ready = true; document.body.dataset.ready = '1'; });
  }
  finish();
})();
