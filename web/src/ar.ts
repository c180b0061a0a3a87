// The AR view (paper §3.3–3.5): the virtual model on a real floor proxy, shaded with the paper's
// material, its baked AO, and the proxy's shadow ratio A/A_real multiplied into the camera image
// (a contact shadow, §3.4). Two ways in:
//  * WebXR immersive-ar with hit-test (Android Chrome): the hit surface becomes the floor proxy,
//    the compositor shows the camera;
//  * the fallback everywhere else (iOS, desktops): the camera as a background quad, 3-DoF tracking
//    from the orientation sensors, a virtual floor `eye` metres below the camera.
import * as THREE from 'three';
import { runInWorker, cancelWorker, Cancelled } from './envlight';
import { type Orientation, type Q } from './scan';
import { floorMaterial, lighting, SHADOWED, MAX_LIGHTS } from './material';

/** Envlight (z up) → three.js (y up) for rotations: a quarter turn about x. */
const ENV_TO_THREE = new THREE.Quaternion().setFromAxisAngle(new THREE.Vector3(1, 0, 0), -Math.PI / 2);

/** three.js camera orientation from a device (screen) → world quaternion [w, x, y, z]: the
 * three.js camera's axes are the device's (x right, y up, looking along −z). */
export function threeCameraQuaternion(q: Q): THREE.Quaternion {
  return ENV_TO_THREE.clone().multiply(new THREE.Quaternion(q[1], q[2], q[3], q[0]));
}

/** Positions (three.js, y up) → envlight (z up): (x, y, z) → (x, −z, y). */
function toEnvPositions(g: THREE.BufferGeometry): { pos: Float32Array; idx: Uint32Array } {
  const p = g.getAttribute('position');
  const pos = new Float32Array(p.count * 3);
  for (let i = 0; i < p.count; i++) pos.set([p.getX(i), -p.getZ(i), p.getY(i)], 3 * i);
  const idx = g.index ? Uint32Array.from(g.index.array as ArrayLike<number>) : Uint32Array.from({ length: p.count }, (_, i) => i);
  return { pos, idx };
}

export interface Baked {
  /** Per-vertex AO (the geometry's vertex order): set it as the geometry's `aoVertex`. */
  vertex: Float32Array;
  floor: THREE.Mesh;
  seconds: number;
  vertices: number;
}

/** Bakes AO for `geometry` standing on y = 0 (its own bounding box's bottom is moved there by
 * the caller) in the "ao" worker, with `progress(done, total)`, and builds the floor proxy's
 * shadow mesh; nothing of the geometry is changed (the caller applies `vertex` if the bake is
 * still wanted). `signal` stops the worker at once: the promise rejects with Cancelled. */
export async function bake(geometry: THREE.BufferGeometry, samples = 64, lightmap = 64, progress: (done: number, total: number) => void = () => {}, signal?: AbortSignal): Promise<Baked> {
  if (signal?.aborted) throw new Cancelled();
  const t0 = performance.now();
  geometry.computeBoundingBox();
  const b = geometry.boundingBox!;
  // The floor proxy reaches 2.5 model widths out, where the model occludes < 1 % of the sky.
  const half = 2.5 * Math.max(b.max.x - b.min.x, b.max.z - b.min.z) + 0.02;
  const { pos, idx } = toEnvPositions(geometry);
  const vertices = pos.length / 3; // before the buffers move to the worker
  const stop = () => cancelWorker('ao');
  signal?.addEventListener('abort', stop, { once: true });
  let r: { vertex: Float32Array; shadow: Float32Array; size: number };
  try {
    r = await runInWorker({ op: 'bake-ao', positions: pos, indices: idx, floorZ: b.min.y, floorHalf: half, samples, lightmap }, [pos.buffer, idx.buffer], ([d, t]: [number, number]) => progress(d, t), 'ao');
  } finally {
    signal?.removeEventListener('abort', stop);
  }
  if (signal?.aborted) throw new Cancelled();
  const n = r.size;
  const s = r.shadow;
  const rgba = new Uint8Array(n * n * 4);
  for (let k = 0; k < n * n; k++) {
    const v = Math.round(255 * Math.min(1, Math.max(0, s[k])));
    rgba.set([v, v, v, 255], 4 * k);
  }
  const tex = new THREE.DataTexture(rgba, n, n, THREE.RGBAFormat, THREE.UnsignedByteType);
  tex.magFilter = tex.minFilter = THREE.LinearFilter;
  tex.needsUpdate = true;
  // The floor is envlight's Mesh::plane: u along +x, texture v = 1 − (y/size + ½) along envlight
  // +y = three.js −z. Centred under the model's bounding box.
  const cx = (b.min.x + b.max.x) / 2;
  const cz = (b.min.z + b.max.z) / 2;
  const plane = new THREE.PlaneGeometry(2 * half, 2 * half);
  plane.rotateX(-Math.PI / 2).translate(cx, b.min.y + 1e-4, cz);
  const uv = plane.getAttribute('uv');
  const pp = plane.getAttribute('position');
  for (let i = 0; i < pp.count; i++) {
    const x = (pp.getX(i) - cx) / (2 * half) + 0.5;
    const yEnv = -(pp.getZ(i) - cz);
    uv.setXY(i, x, 1 - (yEnv / (2 * half) + 0.5));
  }
  const floor = new THREE.Mesh(plane, floorMaterial(tex));
  floor.renderOrder = 1;
  return { vertex: r.vertex, floor, seconds: (performance.now() - t0) / 1e3, vertices };
}

/** A light found in the map (envlight_core::lights::Light, the fields used here). */
export interface FoundLight {
  direction: [number, number, number];
  power: [number, number, number];
  cone_half_angle_deg: number;
  share: number;
}

/** Envlight direction (z up) → three.js (y up): (x, y, z) → (x, z, −y). */
export const envToThree = (d: [number, number, number]) => new THREE.Vector3(d[0], d[2], -d[1]);

/** The lights' direct term and shadow maps (issue 18): writes the shared `lighting` uniforms and
 * renders one depth map per shadowed light, an orthographic view along the light fitted to the
 * model's bounding sphere (what falls outside it is lit), again whenever the model moves or the
 * lights change. */
export class LightRig {
  readonly SIZE = 1024;
  private targets: THREE.WebGLRenderTarget[] = [];
  private cams: THREE.OrthographicCamera[] = [];
  private scene = new THREE.Scene();
  private caster = new THREE.Mesh(new THREE.BufferGeometry(), new THREE.MeshBasicMaterial({ colorWrite: false, side: THREE.DoubleSide }));
  private key = '';
  lights: FoundLight[] = [];
  /** Turns every light about the up axis by this many degrees (tests: the shadow must follow). */
  turn = 0;
  /** The sun-direction marker (an arrow from the model's base towards the strongest light). */
  readonly arrow = new THREE.ArrowHelper(new THREE.Vector3(0, 1, 0), new THREE.Vector3(), 1, 0xffd166, 0.18, 0.09);
  /** The model's bounding sphere (world) the arrow was last placed against (the page fits it to the screen's free band). */
  arrowAt = { center: new THREE.Vector3(), radius: 0 };
  constructor() {
    this.caster.matrixAutoUpdate = false;
    this.scene.add(this.caster);
    this.arrow.visible = false;
    for (let k = 0; k < SHADOWED; k++) {
      const t = new THREE.WebGLRenderTarget(this.SIZE, this.SIZE, { depthBuffer: true, depthTexture: new THREE.DepthTexture(this.SIZE, this.SIZE) });
      this.targets.push(t);
      this.cams.push(new THREE.OrthographicCamera());
      (lighting as Record<string, { value: unknown }>)[`shadowMap${k}`].value = t.depthTexture;
      lighting.shadowTexel.value[k] = 1 / this.SIZE;
    }
  }
  set(lights: FoundLight[]) {
    this.lights = lights.slice(0, MAX_LIGHTS);
    this.key = '';
  }
  /** three.js direction towards light k (with the test turn applied). */
  dir(k: number): THREE.Vector3 {
    return envToThree(this.lights[k].direction).applyAxisAngle(new THREE.Vector3(0, 1, 0), (this.turn * Math.PI) / 180).normalize();
  }
  /** Updates the uniforms and, where needed, the shadow maps for `mesh` as it is now. */
  update(renderer: THREE.WebGLRenderer, mesh: THREE.Mesh, enabled: boolean) {
    const n = enabled ? this.lights.length : 0;
    lighting.nLights.value = n;
    this.arrow.visible = n > 0 && mesh.visible !== false;
    if (!n) return;
    mesh.updateWorldMatrix(true, false);
    const key = `${mesh.matrixWorld.elements.join(',')}|${mesh.geometry.uuid}|${this.turn}|${this.lights.map((l) => l.direction.join(',')).join(';')}`;
    for (let k = 0; k < n; k++) {
      lighting.lightDir.value[k].copy(this.dir(k));
      lighting.lightPower.value[k].set(...this.lights[k].power);
    }
    // The arrow: just outside the model's bounding sphere, pointing at the strongest light.
    const box = new THREE.Box3().setFromObject(mesh);
    const sphere = box.getBoundingSphere(new THREE.Sphere());
    const scale = mesh.parent ? mesh.parent.getWorldScale(new THREE.Vector3()).x : 1;
    const start = sphere.center.clone().addScaledVector(this.dir(0), 1.05 * sphere.radius);
    this.arrow.position.copy(mesh.parent ? mesh.parent.worldToLocal(start) : start);
    this.arrow.setDirection(this.dir(0));
    this.arrow.setLength((0.8 * sphere.radius) / scale, (0.25 * sphere.radius) / scale, (0.12 * sphere.radius) / scale);
    this.arrowAt = { center: sphere.center.clone(), radius: sphere.radius };
    if (key === this.key) return;
    this.key = key;
    this.caster.geometry = mesh.geometry;
    this.caster.matrix.copy(mesh.matrixWorld);
    this.caster.matrixWorld.copy(mesh.matrixWorld);
    const R = sphere.radius * 1.02;
    const prev = renderer.getRenderTarget();
    const xr = renderer.xr.enabled;
    renderer.xr.enabled = false;
    for (let k = 0; k < Math.min(n, SHADOWED); k++) {
      const l = this.dir(k);
      const cam = this.cams[k];
      const D = 3 * R;
      // Far enough for the floor points a low light's shadow reaches (beyond: lit).
      const far = D + R + (4 * R) / Math.max(Math.abs(l.y), 0.1);
      cam.left = cam.bottom = -R;
      cam.right = cam.top = R;
      cam.near = D - R;
      cam.far = far;
      cam.position.copy(sphere.center).addScaledVector(l, D);
      cam.up.set(Math.abs(l.y) > 0.99 ? 1 : 0, Math.abs(l.y) > 0.99 ? 0 : 1, 0);
      cam.lookAt(sphere.center);
      cam.updateProjectionMatrix();
      cam.updateMatrixWorld();
      lighting.shadowMatrix.value[k].multiplyMatrices(cam.projectionMatrix, cam.matrixWorldInverse);
      const tanHalf = Math.tan((Math.max(this.lights[k].cone_half_angle_deg, 0.05) * Math.PI) / 180);
      lighting.shadowSoft.value[k] = (tanHalf * (far - (D - R))) / (2 * R);
      renderer.setRenderTarget(this.targets[k]);
      renderer.clear(true, true, false);
      renderer.render(this.scene, cam);
    }
    renderer.setRenderTarget(prev);
    renderer.xr.enabled = xr;
  }
}

/** The camera image as a background quad that covers the canvas (cropped, not stretched); returns
 * the vertical field of view the virtual camera must use to match it. */
export class Passthrough {
  readonly mesh: THREE.Mesh;
  private tex: THREE.Texture;
  constructor(source: HTMLVideoElement | HTMLCanvasElement | HTMLImageElement) {
    this.tex = source instanceof HTMLVideoElement ? new THREE.VideoTexture(source) : new THREE.Texture(source);
    this.tex.colorSpace = THREE.NoColorSpace; // display-referred already: shown as is
    this.tex.needsUpdate = true;
    this.mesh = new THREE.Mesh(
      new THREE.PlaneGeometry(2, 2),
      new THREE.ShaderMaterial({
        uniforms: { img: { value: this.tex }, scale: { value: new THREE.Vector2(1, 1) } },
        depthTest: false,
        depthWrite: false,
        vertexShader: 'uniform vec2 scale; varying vec2 vUv; void main() { vUv = (uv - 0.5) * scale + 0.5; gl_Position = vec4(position.xy, 1.0, 1.0); }',
        fragmentShader: 'uniform sampler2D img; varying vec2 vUv; void main() { gl_FragColor = texture2D(img, vUv); }',
      }),
    );
    this.mesh.frustumCulled = false;
    this.mesh.renderOrder = -1;
  }
  /** Crops the image to the canvas' aspect; returns the vertical FOV (degrees) of what is shown,
   * given the camera's horizontal FOV on the long side. */
  fit(imgW: number, imgH: number, canvasW: number, canvasH: number, hfovLongDeg: number): number {
    const ia = imgW / imgH;
    const ca = canvasW / canvasH;
    const s = this.mesh.material as THREE.ShaderMaterial;
    // Visible fraction of the image in u and v.
    const su = ca < ia ? ca / ia : 1;
    const sv = ca < ia ? 1 : ia / ca;
    s.uniforms.scale.value.set(su, sv);
    const f = Math.max(imgW, imgH) / 2 / Math.tan((hfovLongDeg * Math.PI) / 360);
    return (2 * Math.atan((imgH * sv) / 2 / f) * 180) / Math.PI;
  }
  dispose() {
    this.tex.dispose();
  }
}

/** 3-DoF tracking: the camera at `eye` above the floor, turned by the sensor. */
export function track(camera: THREE.PerspectiveCamera, o: Orientation, eye: number) {
  const q = o.get();
  if (q) camera.quaternion.copy(threeCameraQuaternion(q));
  camera.position.set(0, eye, 0);
  camera.updateMatrixWorld();
}

/** Where a ray from the camera through normalised device coordinates (x, y) meets the floor
 * y = 0, or null above the horizon. */
export function floorHit(camera: THREE.PerspectiveCamera, x: number, y: number): THREE.Vector3 | null {
  const r = new THREE.Raycaster();
  r.setFromCamera(new THREE.Vector2(x, y), camera);
  const t = -r.ray.origin.y / r.ray.direction.y;
  if (!(t > 0 && t < 50)) return null;
  return r.ray.origin.clone().addScaledVector(r.ray.direction, t);
}

/** WebXR immersive-ar with hit-test, where the browser has it. */
export async function xrSupported(): Promise<boolean> {
  const xr = (navigator as unknown as { xr?: { isSessionSupported(m: string): Promise<boolean> } }).xr;
  if (!xr) return false;
  try {
    return await xr.isSessionSupported('immersive-ar');
  } catch {
    return false;
  }
}

/** Starts a WebXR session: a reticle follows the hit-test, a tap (select) places `group` there
 * (the hit surface is the floor proxy). Resolves when the session ends. */
export async function startXr(renderer: THREE.WebGLRenderer, scene: THREE.Scene, group: THREE.Object3D, overlay: HTMLElement, onPlaced: () => void): Promise<void> {
  const xr = (navigator as any).xr;
  const session = await xr.requestSession('immersive-ar', { requiredFeatures: ['hit-test'], optionalFeatures: ['dom-overlay'], domOverlay: { root: overlay } });
  renderer.xr.enabled = true;
  renderer.xr.setReferenceSpaceType('local');
  await renderer.xr.setSession(session);
  const viewer = await session.requestReferenceSpace('viewer');
  const source = await session.requestHitTestSource({ space: viewer });
  const reticle = new THREE.Mesh(new THREE.RingGeometry(0.06, 0.08, 32).rotateX(-Math.PI / 2), new THREE.MeshBasicMaterial({ color: 0xffffff }));
  reticle.matrixAutoUpdate = false;
  reticle.visible = false;
  scene.add(reticle);
  session.addEventListener('select', () => {
    if (!reticle.visible) return;
    group.position.setFromMatrixPosition(reticle.matrix);
    group.visible = true;
    onPlaced();
  });
  const frameHook = (_t: number, frame: any) => {
    if (!frame) return;
    const ref = renderer.xr.getReferenceSpace();
    const hits = frame.getHitTestResults(source);
    if (hits.length && ref) {
      reticle.visible = true;
      reticle.matrix.fromArray(hits[0].getPose(ref).transform.matrix);
    } else reticle.visible = false;
  };
  (renderer as any).__envlightXrFrame = frameHook;
  await new Promise<void>((resolve) =>
    session.addEventListener('end', () => {
      source.cancel?.();
      scene.remove(reticle);
      renderer.xr.enabled = false;
      (renderer as any).__envlightXrFrame = null;
      resolve();
    }),
  );
}
