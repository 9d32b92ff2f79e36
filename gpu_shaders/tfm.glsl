/* tfm: the light provider of core/methods/tfm.py for shadowmap.glsl's march (compiled before it,
 * with CUSTOM_ARRIVAL defined). The opaque shadow map is shadowmap.glsl's
 * (shadow_visibility); the medium's transmittance comes from the TFM coefficients.
 * Push constants (besides shadowmap.glsl's): tfm_size, tfm_projection (0 transmittance,
 * 1 extinction), bilinear. Sampler tfm_coeffs (RGBA32F): light slot s, layer q, texel
 * (i, j) at ((5 s + q) tfm_size + i, j): layers 0-3 the windowed coefficients
 * w_k c_k, k = 4 q .. 4 q + 3, layer 4 (d_near, d_far) in metres (d_far <= d_near: no medium). */
#define CUSTOM_ARRIVAL
#define SQRT2 1.4142135623730951

vec3 medium_transmittance(vec3 x, vec3 to_light, float dist, int nsteps, float u);
float shadow_visibility(int l, vec3 x, vec3 lift_dir, float lift);

/* core/methods/tfm.py reconstruct, inside one texel. */
float tfm_texel(int slot, ivec2 ij, float z)
{
  if (ij.x < 0 || ij.y < 0 || ij.x >= tfm_size || ij.y >= tfm_size) {
    return 1.0;
  }
  vec4 dd = texelFetch(tfm_coeffs, ivec2((5 * slot + 4) * tfm_size + ij.x, ij.y), 0);
  if (!(dd.y > dd.x) || z <= dd.x) {
    return 1.0;
  }
  float s = clamp((z - dd.x) / (dd.y - dd.x), 0.0, 1.0);
  float acc = 0.0;
  for (int q = 0; q < 4; q++) {
    vec4 c = texelFetch(tfm_coeffs, ivec2((5 * slot + q) * tfm_size + ij.x, ij.y), 0);
    for (int r = 0; r < 4; r++) {
      int k = 4 * q + r;
      float pk = PI * float(k);
      if (tfm_projection == 0) {
        acc += c[r] * (k == 0 ? 1.0 : SQRT2 * cos(pk * s));
      }
      else {
        acc += c[r] * (k == 0 ? s : SQRT2 * sin(pk * s) / pk);
      }
    }
  }
  return clamp(tfm_projection == 0 ? acc : exp(-acc), 0.0, 1.0);
}

float tfm_visibility(int l, vec3 x)
{
  int slot = int(texelFetch(shadow_lights, ivec2(6 * l + 5, 0), 0).x);
  float z;
  vec2 win = light_window(l, x, tfm_size, z);
  if (bilinear == 0) {
    return tfm_texel(slot, ivec2(floor(win)), z);
  }
  float t;
  TEXEL_BILINEAR(tfm_texel, slot, win, z, t)
  return t;
}

vec3 light_arrival(int l, vec3 x, float u, vec3 lift_dir, float lift, out vec3 to_light)
{
  float dist;
  vec3 E = light_incident(l, x, to_light, dist);
  if (texelFetch(shadow_lights, ivec2(6 * l + 5, 0), 0).x < 0.0) {
    return E * medium_transmittance(x, to_light, dist, light_steps, u); /* no map: marched, unshadowed */
  }
  return E * (shadow_visibility(l, x, lift_dir, lift) * tfm_visibility(l, x));
}
