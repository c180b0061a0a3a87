// The paper's shading (§3.3, Eq. 4) as a three.js material: Lo = kd·AO·Ed(n) + ks·Es(ωr), with Ed
// and Es looked up in angular maps (envlight's default layout: +z at the centre, −z on the rim),
// then Reinhard et al. 2002's photographic operator (key a, white point) and sRGB encoding.
// three.js is y-up, envlight z-up: an envlight direction is (x, −z, y) of a three.js one.
import * as THREE from 'three';

const lookup = /* glsl */ `
  const float PI = 3.14159265358979;
  vec3 toEnv(vec3 d) { return vec3(d.x, -d.z, d.y); }
  vec2 angularUV(vec3 d) {
    float r = acos(clamp(d.z, -1.0, 1.0)) / PI;
    float rho = length(d.xy);
    vec2 uv = rho > 1e-8 ? d.xy / rho * r : vec2(0.0);
    return vec2((uv.x + 1.0) * 0.5, (1.0 - uv.y) * 0.5);
  }
  uniform float scale;     // key / log-average luminance
  uniform float white2;    // (white point)^2 in scaled units
  vec3 reinhard(vec3 c) {
    float l = dot(c, vec3(0.2126, 0.7152, 0.0722));
    if (l <= 0.0) return vec3(0.0);
    float ls = l * scale;
    float ld = ls * (1.0 + ls / white2) / (1.0 + ls);
    return c * (ld / l);
  }
  vec3 srgb(vec3 c) {
    c = clamp(c, 0.0, 1.0);
    return mix(c * 12.92, 1.055 * pow(c, vec3(1.0 / 2.4)) - 0.055, step(0.0031308, c));
  }
`;

export function paperMaterial(): THREE.ShaderMaterial {
  return new THREE.ShaderMaterial({
    uniforms: {
      irradiance: { value: null },
      specular: { value: null },
      albedo: { value: new THREE.Color(1, 1, 1) },
      kd: { value: 0.6 },
      ks: { value: 0.3 },
      ao: { value: 1.0 }, // scales the baked AO: 1 = as baked
      scale: { value: 1.0 },
      white2: { value: 1e6 },
    },
    vertexShader: /* glsl */ `
      attribute float aoVertex; // baked AO (paper §3.4), 1 where none is baked
      varying vec3 vN;
      varying vec3 vW;
      varying float vAo;
      void main() {
        vAo = aoVertex;
        vec4 w = modelMatrix * vec4(position, 1.0);
        vW = w.xyz;
        vN = normalize(mat3(modelMatrix) * normal);
        gl_Position = projectionMatrix * viewMatrix * w;
      }`,
    fragmentShader: /* glsl */ `
      ${lookup}
      uniform sampler2D irradiance;
      uniform sampler2D specular;
      uniform vec3 albedo;
      uniform float kd;
      uniform float ks;
      uniform float ao;
      varying vec3 vN;
      varying vec3 vW;
      varying float vAo;
      void main() {
        vec3 n = normalize(vN);
        vec3 v = normalize(cameraPosition - vW);
        vec3 r = reflect(-v, n);
        vec3 ed = texture2D(irradiance, angularUV(toEnv(n))).rgb;
        vec3 es = texture2D(specular, angularUV(toEnv(r))).rgb;
        vec3 lo = kd * albedo * ao * vAo * ed + ks * es;
        gl_FragColor = vec4(srgb(reinhard(lo)), 1.0);
      }`,
  });
}

/** The environment itself as the background, tone mapped with the same operator. */
export function backgroundMaterial(): THREE.ShaderMaterial {
  return new THREE.ShaderMaterial({
    uniforms: { env: { value: null }, scale: { value: 1.0 }, white2: { value: 1e6 } },
    side: THREE.BackSide,
    depthWrite: false,
    vertexShader: /* glsl */ `
      varying vec3 vD;
      void main() {
        vD = position;
        vec4 p = projectionMatrix * modelViewMatrix * vec4(position, 1.0);
        gl_Position = p.xyww;
      }`,
    fragmentShader: /* glsl */ `
      ${lookup}
      uniform sampler2D env;
      varying vec3 vD;
      void main() {
        gl_FragColor = vec4(srgb(reinhard(texture2D(env, angularUV(toEnv(normalize(vD)))).rgb)), 1.0);
      }`,
  });
}

/** An RGB float map as a linearly filtered RGBA texture (half floats where float filtering is missing). */
export function mapTexture(rgb: Float32Array, w: number, h: number, floatLinear: boolean): THREE.DataTexture {
  const rgba = new Float32Array(w * h * 4);
  for (let i = 0; i < w * h; i++) {
    rgba[4 * i] = rgb[3 * i];
    rgba[4 * i + 1] = rgb[3 * i + 1];
    rgba[4 * i + 2] = rgb[3 * i + 2];
    rgba[4 * i + 3] = 1;
  }
  let tex: THREE.DataTexture;
  if (floatLinear) {
    tex = new THREE.DataTexture(rgba, w, h, THREE.RGBAFormat, THREE.FloatType);
  } else {
    const half = new Uint16Array(rgba.length);
    for (let i = 0; i < rgba.length; i++) half[i] = THREE.DataUtils.toHalfFloat(Math.min(rgba[i], 65504));
    tex = new THREE.DataTexture(half, w, h, THREE.RGBAFormat, THREE.HalfFloatType);
  }
  tex.magFilter = THREE.LinearFilter;
  tex.minFilter = THREE.LinearFilter;
  tex.wrapS = THREE.ClampToEdgeWrapping;
  tex.wrapT = THREE.ClampToEdgeWrapping;
  tex.needsUpdate = true;
  return tex;
}
