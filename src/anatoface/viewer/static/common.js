/* anatoface pages: what the viewer (viewer.js) and the landmark picker (picker.js) share, on the global THREE:
 * decoding the base64 typed arrays of the data block, the stage (renderer, camera, lights, orbit controls)
 * and the scan as a three.js object. Defines window.AnatofaceCommon. */
(function () {
  'use strict';

  // ------------------------------------------------------------------ decoding
  function bytes(s) {
    const bin = atob(s);
    const out = new Uint8Array(bin.length);
    for (let i = 0; i < bin.length; i++) out[i] = bin.charCodeAt(i);
    return out;
  }
  const f32 = (s) => new Float32Array(bytes(s).buffer);
  const idx = (m) => (m.index_type === 'u32' ? new Uint32Array(bytes(m.indices).buffer)
    : new Uint16Array(bytes(m.indices).buffer));
  const srgbToLinear = (c) => (c <= 0.04045 ? c / 12.92 : Math.pow((c + 0.055) / 1.055, 2.4));
  // sRGB bytes (r, g, b, r, ...) to linear floats, as three.js vertex colours want them
  function linearColours(u8) {
    const out = new Float32Array(u8.length);
    for (let i = 0; i < u8.length; i++) out[i] = srgbToLinear(u8[i] / 255);
    return out;
  }
  function geometry(m) {
    const g = new THREE.BufferGeometry();
    g.setAttribute('position', new THREE.BufferAttribute(f32(m.positions), 3));
    if (m.indices) g.setIndex(new THREE.BufferAttribute(idx(m), 1));
    return g;
  }
  function el(tag, attrs, ...kids) {
    const e = document.createElement(tag);
    for (const [k, v] of Object.entries(attrs || {})) {
      if (k === 'style') e.style.cssText = v; else if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
      else e.setAttribute(k, v);
    }
    kids.forEach((k) => e.append(k));
    return e;
  }

  // ------------------------------------------------------------------ stage
  // renderer on #canvas inside #view, a camera that carries its key light, orbit controls around the
  // frame's centre; frame = {centre, forward, up, radius} in mm
  function stage(frame) {
    const canvas = document.getElementById('canvas');
    const view = document.getElementById('view');
    const renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
    renderer.setPixelRatio(Math.min(window.devicePixelRatio || 1, 2));
    renderer.setClearColor(0x1b1d22, 1);
    const scene = new THREE.Scene();
    const centre = new THREE.Vector3(...frame.centre);
    const fwd = new THREE.Vector3(...frame.forward).normalize();
    const up = new THREE.Vector3(...frame.up).normalize();
    const right = new THREE.Vector3().crossVectors(up, fwd).normalize();  // subject's left (+x)
    const R = frame.radius || 100;
    const camera = new THREE.PerspectiveCamera(30, 1, R / 50, R * 40);
    camera.up.copy(up);
    scene.add(camera);
    scene.add(new THREE.HemisphereLight(0xffffff, 0x404048, 1.1));
    const key = new THREE.DirectionalLight(0xffffff, 1.6);
    key.position.set(0.4, 0.6, 1.0);
    camera.add(key);  // light follows the camera
    camera.add(key.target);
    key.target.position.set(0, 0, -1);
    const controls = new THREE.OrbitControls(camera, canvas);
    controls.target.copy(centre);
    controls.enableDamping = false;
    const st = { canvas, view, renderer, scene, camera, controls, centre, fwd, up, right, R };
    let pending = false;
    st.render = () => { pending = false; renderer.render(scene, camera); };
    st.requestRender = () => { if (!pending) { pending = true; requestAnimationFrame(st.render); } };
    controls.addEventListener('change', st.requestRender);
    st.resize = () => {
      const w = Math.max(1, view.clientWidth), h = Math.max(1, view.clientHeight);
      renderer.setSize(w, h, false);
      camera.aspect = w / h;
      camera.updateProjectionMatrix();
      st.render();
    };
    // camera on the line from `target` along `dir` at `distance`
    st.place = (target, dir, distance) => {
      controls.target.copy(target);
      camera.position.copy(target).add(dir.clone().normalize().multiplyScalar(distance));
      camera.up.copy(up);
      camera.lookAt(target);
      controls.update();
      st.render();
    };
    return st;
  }

  // ------------------------------------------------------------------ scan
  // the scan block of the data as a three.js object: points (optionally coloured) or a mesh, textured
  // (per-corner colours on the triangles across texture islands) or vertex-coloured.
  // options: material (extra MeshStandardMaterial parameters), points (extra PointsMaterial parameters),
  // renderOrder, errors (array for a failed texture), onSettled (called once the texture loaded or failed).
  // Returns {obj, material, seamMaterial, pending}: pending is true while the texture loads.
  function scanObject(D, R, options) {
    const o = options || {};
    if (D.points) {
      const g = geometry(D);
      const mat = new THREE.PointsMaterial(Object.assign({ size: Math.max(0.3, R / 250), sizeAttenuation: true,
        color: D.colors ? 0xffffff : 0xbfc7d5, vertexColors: !!D.colors }, o.points || {}));
      if (D.colors) g.setAttribute('color', new THREE.BufferAttribute(linearColours(bytes(D.colors)), 3));
      return { obj: new THREE.Points(g, mat), material: mat, seamMaterial: null, pending: false };
    }
    const g = geometry(D);
    g.computeVertexNormals();
    const mat = new THREE.MeshStandardMaterial(Object.assign({ color: 0xbfc7d5, roughness: 0.85, metalness: 0,
      side: THREE.DoubleSide }, o.material || {}));
    if (D.uv) g.setAttribute('uv', new THREE.BufferAttribute(f32(D.uv), 2));
    const out = { obj: null, material: mat, seamMaterial: null, pending: false };
    if (D.texture) {
      out.pending = true;
      new THREE.TextureLoader().load(D.texture, (tex) => {
        tex.colorSpace = THREE.SRGBColorSpace;
        // scan textures are atlases (often photos side by side): mip levels would bleed the
        // background between islands into the seams, so sample the full-resolution image only
        tex.generateMipmaps = false;
        tex.minFilter = THREE.LinearFilter;
        mat.map = tex; mat.color.set(0xffffff); mat.needsUpdate = true;
        out.pending = false;
        if (o.onSettled) o.onSettled();
      }, undefined, () => {
        if (o.errors) o.errors.push('scan texture failed to load');
        out.pending = false;
        if (o.onSettled) o.onSettled();
      });
    } else if (D.colors) {
      g.setAttribute('color', new THREE.BufferAttribute(linearColours(bytes(D.colors)), 3));
      mat.vertexColors = true; mat.color.set(0xffffff);
    }
    out.obj = new THREE.Mesh(g, mat);
    if (o.renderOrder !== undefined) out.obj.renderOrder = o.renderOrder;
    if (D.seam) {  // triangles across texture islands, coloured per corner
      const sg = geometry(D.seam);
      sg.computeVertexNormals();
      sg.setAttribute('color', new THREE.BufferAttribute(linearColours(bytes(D.seam.colors)), 3));
      out.seamMaterial = mat.clone();
      out.seamMaterial.vertexColors = true;
      out.seamMaterial.color.set(0xffffff);
      const sm = new THREE.Mesh(sg, out.seamMaterial);
      if (o.renderOrder !== undefined) sm.renderOrder = o.renderOrder;
      out.obj.add(sm);
    }
    return out;
  }

  window.AnatofaceCommon = { bytes, f32, idx, srgbToLinear, linearColours, geometry, el, stage, scanObject };
})();
