// The paper's shading (§3.3, Eq. 4) as a three.js material: Lo = kd·AO·Ed(n) + ks·Es(ωr), with Ed
// and Es looked up in angular maps (envlight's default layout: +z at the centre, −z on the rim),
// then Reinhard et al. 2002's photographic operator (key a, white point) and sRGB encoding.
// three.js is y-up, envlight z-up: an envlight direction is (x, −z, y) of a three.js one.
//
// With the lights found in the map (issue 18, envlight_core::lights): Ed and Es are the
// remainder's maps (the lights removed) and each light adds its direct term
// V·(kd/π·max(0, n·l) + ks·(s+1)/(2π)·max(0, r·l)^s)·P, P its power ∫(L − surroundings) dω
// (radiance·sr), V its visibility from a shadow map (ar.ts LightRig) filtered by PCSS with the
// penumbra of a disc of the light's solid angle. The floor proxy multiplies the camera image by
// (s·Ed_rem(up) + Σ V·P·cos/π) / (Ed_rem(up) + Σ P·cos/π), s the baked contact-shadow ratio A/A_real:
// the CLI's render_lit ratio (envlight-render trace_primary_lit) for a plane.
import * as THREE from 'three';

/** Lights with a shadow map (the largest shares); up to MAX_LIGHTS get a direct term. */
export const SHADOWED = 4;
export const MAX_LIGHTS = 8;
/** Uniforms shared by the model's and the floor's materials (ar.ts LightRig writes them). */
export const lighting = {
  nLights: { value: 0 },
  lightDir: { value: Array.from({ length: MAX_LIGHTS }, () => new THREE.Vector3(0, 1, 0)) },
  lightPower: { value: Array.from({ length: MAX_LIGHTS }, () => new THREE.Vector3()) },
  shadowMatrix: { value: Array.from({ length: SHADOWED }, () => new THREE.Matrix4()) },
  /** Per shadow map: tan(half-angle) × depth range / frustum width (penumbra radius in uv per unit depth). */
  shadowSoft: { value: new Array(SHADOWED).fill(0) },
  /** Per shadow map: one texel in uv. */
  shadowTexel: { value: new Array(SHADOWED).fill(1 / 1024) },
  ...Object.fromEntries(Array.from({ length: SHADOWED }, (_, k) => [`shadowMap${k}`, { value: null as THREE.Texture | null }])),
  /** The remainder's irradiance at the floor's normal comes from this map (the model's own). */
  irradianceRem: { value: null as THREE.Texture | null },
  /** 0: the floor ignores the baked contact shadow (tests isolate the lights' shadow). */
  contact: { value: 1 },
};

/** GLSL: PCSS visibility from shadow map k and the direct light of every light. */
const direct = /* glsl */ `
  uniform int nLights;
  uniform vec3 lightDir[${MAX_LIGHTS}];
  uniform vec3 lightPower[${MAX_LIGHTS}];
  uniform mat4 shadowMatrix[${SHADOWED}];
  uniform float shadowSoft[${SHADOWED}];
  uniform float shadowTexel[${SHADOWED}];
  ${Array.from({ length: SHADOWED }, (_, k) => `uniform sampler2D shadowMap${k};`).join('\n  ')}
  const int TAPS = 16;
  const vec2 DISC[16] = vec2[16](
    vec2(-0.942, -0.399), vec2(0.946, -0.769), vec2(-0.094, -0.929), vec2(0.345, 0.294),
    vec2(-0.916, 0.458), vec2(-0.815, -0.879), vec2(-0.383, 0.277), vec2(0.975, 0.756),
    vec2(0.443, -0.975), vec2(0.537, -0.474), vec2(-0.265, -0.419), vec2(0.792, 0.191),
    vec2(-0.242, 0.997), vec2(-0.814, 0.914), vec2(0.200, 0.786), vec2(0.144, -0.141));
  // Percentage-closer soft shadows (Fernando 2005): the mean blocker depth over a search disc sets
  // the penumbra radius (receiver − blocker) · tan(half-angle) of a disc light, then PCF over it.
  float visibility(sampler2D sm, mat4 m, float soft, float texel, vec3 w, float bias) {
    vec4 p = m * vec4(w, 1.0);
    vec3 c = p.xyz * 0.5 + 0.5;
    if (c.x <= 0.0 || c.y <= 0.0 || c.x >= 1.0 || c.y >= 1.0 || c.z >= 1.0) return 1.0;
    float z = c.z - bias;
    float search = max(3.0 * texel, soft * c.z);
    float blockers = 0.0;
    float sum = 0.0;
    for (int i = 0; i < TAPS; i++) {
      float d = texture2D(sm, c.xy + DISC[i] * search).r;
      if (d < z) { blockers += d; sum += 1.0; }
    }
    if (sum == 0.0) return 1.0;
    float radius = max(1.5 * texel, soft * (z - blockers / sum));
    float lit = 0.0;
    for (int i = 0; i < TAPS; i++) lit += texture2D(sm, c.xy + DISC[i] * radius).r < z ? 0.0 : 1.0;
    return lit / float(TAPS);
  }
  float shadowOf(int k, vec3 w, float bias) {
    ${Array.from({ length: SHADOWED }, (_, k) => `if (k == ${k}) return visibility(shadowMap${k}, shadowMatrix[${k}], shadowSoft[${k}], shadowTexel[${k}], w, bias);`).join('\n    ')}
    return 1.0;
  }
`;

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
      shininess: { value: 1.0 }, // the specular map's exponent (for the lights' lobe)
      aoMap: { value: null }, // envlight bake-ao's lightmap (.ao.exr) on TEXCOORD_1
      useAoMap: { value: 0 },
      ...lighting,
    },
    vertexShader: /* glsl */ `
      attribute float aoVertex; // baked AO (paper §3.4), 1 where none is baked
      attribute vec2 uv1; // lightmap UVs (TEXCOORD_1), where the mesh has them
      varying vec2 vUv1;
      varying vec3 vN;
      varying vec3 vW;
      varying float vAo;
      varying float vScale;
      void main() {
        vAo = aoVertex;
        vUv1 = uv1;
        vScale = length(vec3(modelMatrix[0]));
        vec4 w = modelMatrix * vec4(position, 1.0);
        vW = w.xyz;
        vN = normalize(mat3(modelMatrix) * normal);
        gl_Position = projectionMatrix * viewMatrix * w;
      }`,
    fragmentShader: /* glsl */ `
      ${lookup}
      ${direct}
      uniform float shininess;
      uniform sampler2D aoMap;
      uniform float useAoMap;
      varying vec2 vUv1;
      uniform sampler2D irradiance;
      uniform sampler2D specular;
      uniform vec3 albedo;
      uniform float kd;
      uniform float ks;
      uniform float ao;
      varying vec3 vN;
      varying vec3 vW;
      varying float vAo;
      varying float vScale;
      void main() {
        vec3 n = normalize(vN);
        vec3 v = normalize(cameraPosition - vW);
        vec3 r = reflect(-v, n);
        vec3 ed = texture2D(irradiance, angularUV(toEnv(n))).rgb;
        vec3 es = texture2D(specular, angularUV(toEnv(r))).rgb;
        float a = useAoMap > 0.5 ? texture2D(aoMap, vUv1).r : vAo;
        vec3 lo = kd * albedo * ao * a * ed + ks * es;
        for (int k = 0; k < ${MAX_LIGHTS}; k++) {
          if (k >= nLights) break;
          vec3 l = lightDir[k];
          float cn = dot(n, l);
          if (cn <= 0.0) continue;
          // Normal offset against self-shadowing acne (a few shadow-map texels along n).
          float v = k < ${SHADOWED} ? shadowOf(k, vW + n * 0.01 * vScale, 0.002) : 1.0;
          float cr = max(dot(r, l), 0.0);
          lo += v * lightPower[k] * (kd * albedo * cn / PI + ks * (shininess + 1.0) / (2.0 * PI) * pow(cr, shininess));
        }
        gl_FragColor = vec4(srgb(reinhard(lo)), 1.0);
      }`,
  });
}

/** The floor proxy: multiplied into the camera image (MultiplyBlending) by the ratio of the
 * module docs; `shadow` is the baked contact-shadow ratio A/A_real on the floor's uv. */
export function floorMaterial(shadow: THREE.Texture): THREE.ShaderMaterial {
  return new THREE.ShaderMaterial({
    uniforms: { shadow: { value: shadow }, ...lighting },
    transparent: true,
    depthWrite: false,
    blending: THREE.MultiplyBlending,
    premultipliedAlpha: true,
    vertexShader: 'varying vec2 vUv; varying vec3 vW; void main() { vUv = uv; vec4 w = modelMatrix * vec4(position, 1.0); vW = w.xyz; gl_Position = projectionMatrix * viewMatrix * w; }',
    fragmentShader: /* glsl */ `
      ${lookup}
      ${direct}
      uniform sampler2D shadow;
      uniform sampler2D irradianceRem;
      uniform float contact;
      varying vec2 vUv;
      varying vec3 vW;
      void main() {
        // The outer 15 % of the contact shadow fades to 1 so the proxy's square edge never shows
        // (the baked ratio there is within noise of 1 already).
        vec2 e = min(vUv, 1.0 - vUv);
        float f = smoothstep(0.0, 0.15, min(e.x, e.y)) * contact;
        vec3 s = mix(vec3(1.0), texture2D(shadow, vUv).rgb, f);
        if (nLights == 0) { gl_FragColor = vec4(s, 1.0); return; }
        vec3 ed = texture2D(irradianceRem, angularUV(vec3(0.0, 0.0, 1.0))).rgb;
        vec3 wi = s * ed; // with the model
        vec3 wo = ed; // without it
        for (int k = 0; k < ${MAX_LIGHTS}; k++) {
          if (k >= nLights) break;
          float c = lightDir[k].y;
          if (c <= 0.0) continue;
          vec3 d = lightPower[k] * c / PI;
          float v = k < ${SHADOWED} ? shadowOf(k, vW, 0.001) : 1.0;
          wi += v * d;
          wo += d;
        }
        gl_FragColor = vec4(clamp(wi / max(wo, vec3(1e-20)), 0.0, 1.0), 1.0);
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
