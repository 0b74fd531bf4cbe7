// The lifelike character viewer: the GLB of an output folder with orbit controls,
// one slider per blendshape (mesh.extras.targetNames), the thesis-7 expression presets, toggles for
// hair / wireframe / coarse mesh / the pixel-aligned face instead of the head, and a movable light
// that rakes across the wrinkles.
//
// Hair arrives as a LINES primitive with _WIDTH, _REGION, COLOR_0 (each strand's colour sampled
// from the photo) and its own morph targets (Eq. 5.1). Lines
// are one pixel wide in WebGL, so the strands are drawn as camera-facing ribbons (one quad per
// segment, width from _WIDTH with a minimum in pixels), and the morph deltas are applied to the
// ribbon's points here on the CPU whenever a weight changes, so the beard follows the skin.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';

const $ = (id) => document.getElementById(id);

const RIBBON_VERTEX = /* glsl */ `
attribute vec3 other;   // the segment's other end
attribute float side;   // +-1, negated on the segment's second end (its "other" points backwards)
attribute float width;  // strand width at this point (model units, from _WIDTH)
attribute vec3 strandColor;  // the strand's colour sampled from the photo (COLOR_0), linear
uniform vec2 resolution;
uniform float minPixels;
varying vec3 vTangent;
varying vec3 vView;
varying vec3 vColor;
void main() {
  vColor = strandColor;
  vec4 a = modelViewMatrix * vec4(position, 1.0);
  vec4 b = modelViewMatrix * vec4(other, 1.0);
  vTangent = normalize(b.xyz - a.xyz + vec3(1e-9));
  vView = -a.xyz;
  vec4 ca = projectionMatrix * a;
  vec4 cb = projectionMatrix * b;
  vec2 sa = ca.xy / ca.w * resolution * 0.5;
  vec2 sb = cb.xy / cb.w * resolution * 0.5;
  vec2 d = sb - sa;
  float len = length(d);
  vec2 dir = len > 1e-6 ? d / len : vec2(1.0, 0.0);
  vec2 perp = vec2(-dir.y, dir.x);
  float scale = length(modelViewMatrix[0].xyz);
  float pxPerUnit = projectionMatrix[1][1] * resolution.y * 0.5 / max(-a.z, 1e-6);
  float px = max(width * scale * pxPerUnit, minPixels);
  ca.xy += perp * side * px / resolution * ca.w;
  gl_Position = ca;
}`;

const RIBBON_FRAGMENT = /* glsl */ `
uniform vec3 color;
uniform float useStrandColor;  // 1 when the GLB carries COLOR_0 on the hair
uniform vec3 lightDir;  // view space, toward the light
uniform float lightIntensity;
uniform float ambient;  // the hemisphere light's intensity
varying vec3 vTangent;
varying vec3 vView;
varying vec3 vColor;
void main() {
  // Kajiya-Kay: diffuse by the sine of the light-tangent angle, a highlight by the sine of the
  // half-vector-tangent angle; scaled like three's Lambert (albedo / pi) so the beard and the
  // skin texture keep their relative brightness under the same lights.
  vec3 t = normalize(vTangent);
  float tl = dot(t, lightDir);
  float th = dot(t, normalize(lightDir + normalize(vView)));
  float diffuse = sqrt(max(0.0, 1.0 - tl * tl));
  float highlight = pow(sqrt(max(0.0, 1.0 - th * th)), 60.0);
  vec3 base = mix(color, vColor, useStrandColor);
  vec3 lit = base * (ambient + lightIntensity * diffuse) / 3.14159265 + 0.025 * lightIntensity * highlight;
  gl_FragColor = vec4(lit, 1.0);
  #include <colorspace_fragment>
}`;

class HairRibbons {
  // Ribbons for the segments of a glTF LINES primitive, with its morph targets applied on the CPU.
  constructor(lines) {
    const geometry = lines.geometry;
    const position = geometry.getAttribute('position');
    this.count = position.count;
    this.base = position.array.length === position.count * 3 ? position.array : readVec3(position);
    this.current = Float32Array.from(this.base);
    const widthAttr = geometry.getAttribute('_width');
    const widths = widthAttr ? Float32Array.from({ length: this.count }, (_, i) => widthAttr.getX(i)) : new Float32Array(this.count).fill(0);
    const index = geometry.index ? geometry.index.array : Uint32Array.from({ length: this.count }, (_, i) => i);
    const nSeg = Math.floor(index.length / 2);
    // four ribbon vertices per segment, as point indices: start -/+ side, end (reversed direction) -/+
    this.own = new Uint32Array(nSeg * 4);
    this.other = new Uint32Array(nSeg * 4);
    const side = new Float32Array(nSeg * 4);
    const width = new Float32Array(nSeg * 4);
    const colorAttr = geometry.getAttribute('color');  // glTF COLOR_0: one colour per strand, per point
    const strandColor = new Float32Array(nSeg * 12);
    const tris = new Uint32Array(nSeg * 6);
    for (let s = 0; s < nSeg; s++) {
      const a = index[2 * s], b = index[2 * s + 1], v = 4 * s;
      this.own.set([a, a, b, b], v);
      this.other.set([b, b, a, a], v);
      side.set([-1, 1, -1, 1], v);  // on the end vertices the direction is reversed, so is the side
      width.set([widths[a], widths[a], widths[b], widths[b]], v);
      if (colorAttr) {
        for (const [k, p] of [a, a, b, b].entries()) {
          strandColor.set([colorAttr.getX(p), colorAttr.getY(p), colorAttr.getZ(p)], 3 * (v + k));
        }
      }
      tris.set([v, v + 1, v + 2, v, v + 2, v + 3], 6 * s);
    }
    this.geometry = new THREE.BufferGeometry();
    this.positionAttr = new THREE.BufferAttribute(new Float32Array(nSeg * 12), 3);
    this.otherAttr = new THREE.BufferAttribute(new Float32Array(nSeg * 12), 3);
    this.positionAttr.setUsage(THREE.DynamicDrawUsage);
    this.otherAttr.setUsage(THREE.DynamicDrawUsage);
    this.geometry.setAttribute('position', this.positionAttr);
    this.geometry.setAttribute('other', this.otherAttr);
    this.geometry.setAttribute('side', new THREE.BufferAttribute(side, 1));
    this.geometry.setAttribute('width', new THREE.BufferAttribute(width, 1));
    this.geometry.setAttribute('strandColor', new THREE.BufferAttribute(strandColor, 3));
    this.geometry.setIndex(new THREE.BufferAttribute(tris, 1));
    const srcColor = lines.material && lines.material.color ? lines.material.color : new THREE.Color(0.08, 0.06, 0.05);
    this.material = new THREE.ShaderMaterial({
      vertexShader: RIBBON_VERTEX,
      fragmentShader: RIBBON_FRAGMENT,
      side: THREE.DoubleSide,
      uniforms: {
        resolution: { value: new THREE.Vector2(1, 1) },
        minPixels: { value: 1.25 },
        color: { value: srcColor.clone() },
        useStrandColor: { value: colorAttr ? 1 : 0 },
        lightDir: { value: new THREE.Vector3(0, 0, 1) },
        lightIntensity: { value: 1 },
        ambient: { value: 0.6 },
      },
    });
    this.mesh = new THREE.Mesh(this.geometry, this.material);
    this.mesh.name = 'hair-ribbons';
    this.mesh.frustumCulled = false;  // the morphs move it; bounds would go stale
    this.mesh.matrixAutoUpdate = false;
    this.mesh.matrix.copy(lines.matrix);
    lines.parent.add(this.mesh);
    lines.visible = false;
    // Morph deltas by name (GLTFLoader keeps glTF's relative targets, densified). Most targets move
    // few strands (a brow target does not move the beard), so keep only the moving points: memory
    // and update time then grow with what moves, not with targets x points.
    this.deltas = new Map();
    const dict = lines.morphTargetDictionary || {};
    const morphs = geometry.morphAttributes.position || [];
    for (const [name, k] of Object.entries(dict)) {
      if (!morphs[k]) continue;
      const dense = morphs[k].array.length === this.count * 3 ? morphs[k].array : readVec3(morphs[k]);
      const moving = [];
      for (let i = 0; i < this.count; i++) {
        if (dense[3 * i] !== 0 || dense[3 * i + 1] !== 0 || dense[3 * i + 2] !== 0) moving.push(i);
      }
      const index = Uint32Array.from(moving);
      const values = new Float32Array(3 * index.length);
      index.forEach((p, j) => values.set(dense.subarray(3 * p, 3 * p + 3), 3 * j));
      this.deltas.set(name, { index, values });
    }
    geometry.morphAttributes = {};  // the hidden LineSegments is never drawn: let the dense copies go
    this.update(new Map());
  }

  update(weights) {
    // Eq. (4.7) on the strands: p(a) = p(0) + sum_k a_k d_k, with the deltas of Eq. (5.1).
    const cur = this.current;
    cur.set(this.base);
    for (const [name, { index, values }] of this.deltas) {
      const w = weights.get(name) || 0;
      if (w === 0) continue;
      for (let j = 0; j < index.length; j++) {
        const o = 3 * index[j];
        cur[o] += w * values[3 * j]; cur[o + 1] += w * values[3 * j + 1]; cur[o + 2] += w * values[3 * j + 2];
      }
    }
    const pos = this.positionAttr.array, oth = this.otherAttr.array;
    for (let v = 0; v < this.own.length; v++) {
      const a = 3 * this.own[v], b = 3 * this.other[v], o = 3 * v;
      pos[o] = cur[a]; pos[o + 1] = cur[a + 1]; pos[o + 2] = cur[a + 2];
      oth[o] = cur[b]; oth[o + 1] = cur[b + 1]; oth[o + 2] = cur[b + 2];
    }
    this.positionAttr.needsUpdate = true;
    this.otherAttr.needsUpdate = true;
  }
}

function readVec3(attr) {
  const out = new Float32Array(attr.count * 3);
  for (let i = 0; i < attr.count; i++) {
    out[3 * i] = attr.getX(i); out[3 * i + 1] = attr.getY(i); out[3 * i + 2] = attr.getZ(i);
  }
  return out;
}

function softwareRenderer() {
  const gl = document.createElement('canvas').getContext('webgl2');
  if (!gl) return false;
  const info = gl.getExtension('WEBGL_debug_renderer_info');
  const name = info ? gl.getParameter(info.UNMASKED_RENDERER_WEBGL) : gl.getParameter(gl.RENDERER);
  const lose = gl.getExtension('WEBGL_lose_context');
  if (lose) lose.loseContext();
  return /swiftshader|llvmpipe|softpipe|software/i.test(String(name));
}

function meshName(parser, object) {
  const assoc = parser.associations.get(object);
  if (assoc && assoc.meshes !== undefined) return parser.json.meshes[assoc.meshes].name || '';
  return object.name || '';
}

export async function start(config) {
  const stage = $('stage');
  // Multisampling costs 2-4x per frame on a software rasteriser (headless CI, VMs): only on GPUs.
  const software = softwareRenderer();
  const renderer = new THREE.WebGLRenderer({ antialias: !software, preserveDrawingBuffer: true });
  renderer.setPixelRatio(software ? 1 : Math.min(window.devicePixelRatio || 1, 2));
  renderer.outputColorSpace = THREE.SRGBColorSpace;
  stage.prepend(renderer.domElement);
  const scene = new THREE.Scene();
  scene.background = new THREE.Color(0x1d1f22);
  const camera = new THREE.PerspectiveCamera(30, 1, 0.001, 100);
  const controls = new OrbitControls(camera, renderer.domElement);
  const hemisphere = new THREE.HemisphereLight(0xdde4ff, 0x332a22, 0.6);
  scene.add(hemisphere);
  const light = new THREE.DirectionalLight(0xffffff, 2.8);
  scene.add(light, light.target);

  let frames = 0, pending = false, hair = null;
  const size = new THREE.Vector2();
  function draw() {
    pending = false;
    if (hair) {
      const dir = light.position.clone().sub(light.target.position).normalize().transformDirection(camera.matrixWorldInverse);
      hair.material.uniforms.lightDir.value.copy(dir);
      hair.material.uniforms.lightIntensity.value = light.intensity;
      hair.material.uniforms.ambient.value = hemisphere.intensity;
      renderer.getDrawingBufferSize(size);
      hair.material.uniforms.resolution.value.copy(size);
    }
    renderer.render(scene, camera);
    frames++;
  }
  function requestRender() {
    if (!pending) { pending = true; requestAnimationFrame(draw); }
  }
  function resize() {
    const w = Math.max(1, stage.clientWidth), h = Math.max(1, stage.clientHeight);
    renderer.setSize(w, h, false);
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
    requestRender();
  }
  new ResizeObserver(() => requestAnimationFrame(resize)).observe(stage);  // not inside the observer: no "loop" error
  controls.addEventListener('change', requestRender);

  // fetch + parse rather than loader.loadAsync: three's progress stream re-wraps the body, and
  // chromium then now and then logs the fully read GLB request as net::ERR_ABORTED
  // the head by default; ?face=1 shows the pixel-aligned face (face.glb) instead
  const showFace = !!config.face_glb && new URLSearchParams(location.search).get('face') === '1';
  const glbUrl = showFace ? config.face_glb : config.glb;
  const response = await fetch(glbUrl, { cache: 'no-store' });
  if (!response.ok) throw new Error(`${glbUrl}: HTTP ${response.status}`);
  const gltf = await new GLTFLoader().parseAsync(await response.arrayBuffer(), glbUrl.replace(/[^/]*$/, ''));
  scene.add(gltf.scene);
  gltf.scene.updateMatrixWorld(true);
  const parser = gltf.parser;
  const morphing = [];  // every object with named morph targets (skin, coarse mesh)
  let face = null, coarse = null, lines = null;
  gltf.scene.traverse((object) => {
    const name = meshName(parser, object);
    if (object.isLineSegments && !lines) lines = object;
    else if (object.isMesh) {
      if (name === 'coarse') coarse = object;
      else if (!face || Object.keys(object.morphTargetDictionary || {}).length > Object.keys(face.morphTargetDictionary || {}).length) face = object;
    }
    if (object.isMesh && object.morphTargetDictionary) morphing.push(object);
  });
  if (!face) throw new Error(`${glbUrl} holds no triangle mesh`);
  hair = lines ? new HairRibbons(lines) : null;
  const surfaces = [face, coarse].filter(Boolean);
  for (const s of surfaces) {
    const mats = Array.isArray(s.material) ? s.material : [s.material];
    for (const m of mats) m.side = THREE.DoubleSide;  // the face is an open surface: seen from behind too
  }

  // target names: the skin's order first (mesh.extras.targetNames), then names only other meshes have
  const names = [];
  const addNames = (obj) => {
    const list = (obj.userData && Array.isArray(obj.userData.targetNames)) ? obj.userData.targetNames : Object.keys(obj.morphTargetDictionary || {});
    for (const n of list) if (!names.includes(n)) names.push(n);
  };
  addNames(face);
  for (const obj of morphing) addNames(obj);
  if (hair) for (const n of hair.deltas.keys()) if (!names.includes(n)) names.push(n);
  const weights = new Map(names.map((n) => [n, 0]));

  function applyWeights() {
    for (const obj of morphing) {
      const dict = obj.morphTargetDictionary;
      for (const [n, k] of Object.entries(dict)) obj.morphTargetInfluences[k] = weights.get(n) || 0;
    }
    if (hair) hair.update(weights);
    for (const input of document.querySelectorAll('#targets input[type=range]')) {
      const w = weights.get(input.dataset.target) || 0;
      if (Number(input.value) !== w) input.value = String(w);
      input.nextElementSibling.textContent = w.toFixed(2);
    }
    requestRender();
  }

  // camera framing: the face looks toward +Z in export space
  // the rest shape only: three's bounds of a morphed geometry hold every target's extent
  const box = new THREE.Box3().setFromBufferAttribute(face.geometry.getAttribute('position')).applyMatrix4(face.matrixWorld);
  const centre = box.getCenter(new THREE.Vector3());
  const extent = box.getSize(new THREE.Vector3());
  const tanHalf = Math.tan(THREE.MathUtils.degToRad(camera.fov / 2));
  const aspect = Math.max(stage.clientWidth, 1) / Math.max(stage.clientHeight, 1);
  const distance = Math.max(extent.y, extent.x / aspect, 1e-6) / 2 / tanHalf * 1.2 + extent.z / 2;
  camera.near = distance / 100; camera.far = distance * 100;
  camera.position.copy(centre).add(new THREE.Vector3(0, 0, distance));
  camera.updateProjectionMatrix();
  controls.target.copy(centre);
  controls.update();

  // the light: azimuth around the head (0 = from the front), elevation above it
  function placeLight() {
    const az = THREE.MathUtils.degToRad(Number($('light-azimuth').value));
    const el = THREE.MathUtils.degToRad(Number($('light-elevation').value));
    light.position.copy(centre).add(new THREE.Vector3(Math.sin(az) * Math.cos(el), Math.sin(el), Math.cos(az) * Math.cos(el)).multiplyScalar(distance));
    light.target.position.copy(centre);
    light.intensity = Number($('light-intensity').value);
    for (const id of ['light-azimuth', 'light-elevation', 'light-intensity']) $(id + '-value').textContent = $(id).value;
    requestRender();
  }
  for (const id of ['light-azimuth', 'light-elevation', 'light-intensity']) $(id).addEventListener('input', placeLight);
  placeLight();
  let drag = null;  // Shift + drag moves the light instead of the camera
  renderer.domElement.addEventListener('pointerdown', (e) => {
    if (!e.shiftKey) return;
    controls.enabled = false;
    drag = { x: e.clientX, y: e.clientY, az: Number($('light-azimuth').value), el: Number($('light-elevation').value) };
  });
  window.addEventListener('pointermove', (e) => {
    if (!drag) return;
    $('light-azimuth').value = String(Math.round(((drag.az + (e.clientX - drag.x) * 0.5 + 540) % 360) - 180));
    $('light-elevation').value = String(Math.max(-85, Math.min(85, Math.round(drag.el - (e.clientY - drag.y) * 0.5))));
    placeLight();
  });
  window.addEventListener('pointerup', () => { if (drag) { drag = null; controls.enabled = true; } });

  // toggles
  $('row-hair').hidden = !hair;
  $('row-hair-px').hidden = !hair;
  $('row-face').hidden = !config.face_glb;
  $('toggle-face').checked = showFace;
  $('toggle-face').addEventListener('change', () => {
    const query = new URLSearchParams(location.search);
    if ($('toggle-face').checked) query.set('face', '1'); else query.delete('face');
    location.search = query.toString();
  });
  $('row-coarse').hidden = !coarse;
  if (coarse) {
    coarse.visible = false;
    if (!coarse.morphTargetDictionary) $('row-coarse').querySelector('label').textContent += ' (no expressions)';
  }
  $('toggle-hair').addEventListener('change', () => { if (hair) hair.mesh.visible = $('toggle-hair').checked; requestRender(); });
  $('toggle-wireframe').addEventListener('change', () => {
    for (const s of surfaces) for (const m of [s.material].flat()) m.wireframe = $('toggle-wireframe').checked;
    requestRender();
  });
  const photoMaps = new Map();  // material -> its base colour texture, for the clay toggle
  for (const s of surfaces) for (const m of [s.material].flat()) if (m.map) photoMaps.set(m, m.map);
  $('row-clay').hidden = photoMaps.size === 0;
  $('toggle-clay').addEventListener('change', () => {
    for (const [m, map] of photoMaps) { m.map = $('toggle-clay').checked ? null : map; m.needsUpdate = true; }
    requestRender();
  });
  $('toggle-coarse').addEventListener('change', () => {
    if (!coarse) return;
    coarse.visible = $('toggle-coarse').checked;
    face.visible = !coarse.visible;
    requestRender();
  });
  $('hair-px').addEventListener('input', () => {
    $('hair-px-value').textContent = $('hair-px').value;
    if (hair) hair.material.uniforms.minPixels.value = Number($('hair-px').value);
    requestRender();
  });

  // one slider per blendshape
  const targets = $('targets');
  names.forEach((name, i) => {
    const row = document.createElement('div');
    row.className = 'row target';
    row.dataset.target = name;
    const label = document.createElement('label');
    label.textContent = name;
    label.title = name;
    label.htmlFor = `target-${i}`;
    const input = document.createElement('input');
    Object.assign(input, { type: 'range', min: '0', max: '1', step: '0.01', value: '0', id: `target-${i}` });
    input.dataset.target = name;
    const out = document.createElement('output');
    out.textContent = '0.00';
    input.addEventListener('input', () => { weights.set(name, Number(input.value)); clearPresets(); applyWeights(); });
    row.append(label, input, out);
    targets.append(row);
  });
  $('section-targets').hidden = names.length === 0;
  $('filter').addEventListener('input', () => {
    const q = $('filter').value.trim().toLowerCase();
    for (const row of targets.children) row.hidden = q !== '' && !row.dataset.target.toLowerCase().includes(q);
  });

  // the thesis-7 presets: a target of that name, else a mix of existing targets (result.json or ARKit recipes)
  const presets = $('presets');
  const available = {};
  for (const p of config.preset_names) {
    if (weights.has(p)) available[p] = { [p]: 1 };
    else {  // a mix counts when the rig has the units carrying at least half of its weight
      const all = Object.entries(config.presets[p] || {});
      const mix = Object.fromEntries(all.filter(([u]) => weights.has(u)));
      const mass = (entries) => entries.reduce((sum, [, w]) => sum + Math.abs(w), 0);
      if (all.length && mass(Object.entries(mix)) >= 0.5 * mass(all)) available[p] = mix;
    }
  }
  function clearPresets() { for (const b of presets.children) b.classList.remove('active'); }
  function setPreset(p) {
    for (const n of names) weights.set(n, 0);
    for (const [u, w] of Object.entries(available[p] || {})) weights.set(u, w);
    clearPresets();
    const button = presets.querySelector(`button[data-preset="${p}"]`);
    if (button) button.classList.add('active');
    applyWeights();
  }
  const presetNames = Object.keys(available);
  for (const p of ['neutral', ...presetNames]) {
    const button = document.createElement('button');
    button.textContent = p;
    button.dataset.preset = p;
    button.addEventListener('click', () => setPreset(p));
    presets.append(button);
  }
  $('section-presets').hidden = presetNames.length === 0;

  // info
  const faceGeo = face.geometry;
  const nStrands = hair ? hair.geometry.index.count / 6 : 0;
  $('title').textContent = config.title || 'lifelike';
  $('info').textContent = `${faceGeo.getAttribute('position').count.toLocaleString()} vertices, ` +
    `${names.length} blendshapes` + (hair ? `, ${hair.count.toLocaleString()} hair points (${nStrands.toLocaleString()} segments)` : '') +
    '. Drag to orbit, wheel to zoom, right-drag to pan.';
  if (config.report) { $('report-link').hidden = false; $('report-href').href = config.report; }

  applyWeights();
  resize();
  draw();

  // a small API for tests and the console
  window.lifelike = {
    state: 'ready',
    targetNames: names.slice(),
    presets: presetNames,
    hasHair: !!hair,
    hasCoarse: !!coarse,
    softwareRendering: software,
    hairTargetNames: hair ? [...hair.deltas.keys()] : [],
    setWeight(name, w) { if (!weights.has(name)) throw new Error(`no blendshape ${name}`); weights.set(name, w); applyWeights(); },
    setPreset,
    weights: () => Object.fromEntries(weights),
    hairPositions: () => (hair ? Array.from(hair.current) : []),
    frames: () => frames,
    renderNow() { draw(); return frames; },
    timeFrame() {  // milliseconds for one frame, finished (a one-pixel read waits for the GPU)
      const gl = renderer.getContext(), pixel = new Uint8Array(4), start = performance.now();
      draw();
      gl.readPixels(0, 0, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, pixel);
      return performance.now() - start;
    },
  };
  document.body.dataset.state = 'ready';
}
