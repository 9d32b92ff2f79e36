/* dsm: the light provider of core/methods/dsm.py for shadowmap.glsl's march (compiled before it,
 * with CUSTOM_ARRIVAL defined so shadowmap.glsl leaves light_arrival to this file).
 * Push constants (besides shadowmap.glsl's): nodes (per texel, even), bilinear.
 * Sampler dsm_nodes (RGBA32F): light slot s, node pair p, texel (i, j) at
 * ((s * nodes / 2 + p) * map_size + i, j) = (z_2p, V_2p, z_2p+1, V_2p+1); depths in metres,
 * unused nodes at depth 1e30 with the last value (core/numerics/deep_shadow.py pack). */
#define CUSTOM_ARRIVAL

vec3 medium_transmittance(vec3 x, vec3 to_light, float dist, int nsteps, float u);

vec2 dsm_node(int slot, ivec2 ij, int k)
{
  vec4 pair = texelFetch(dsm_nodes, ivec2((slot * (nodes / 2) + k / 2) * map_size + ij.x, ij.y), 0);
  return (k % 2 == 0) ? pair.xy : pair.zw;
}

/* core/numerics/deep_shadow.py evaluate: binary search, linear between nodes, clamped. */
float dsm_texel(int slot, ivec2 ij, float z)
{
  if (ij.x < 0 || ij.y < 0 || ij.x >= map_size || ij.y >= map_size) {
    return 1.0;
  }
  int lo = 0;
  int hi = nodes - 1;
  for (int s = 1; s < nodes; s *= 2) {
    int mid = (lo + hi) / 2;
    if (hi - lo > 1) {
      if (dsm_node(slot, ij, mid).x <= z) {
        lo = mid;
      }
      else {
        hi = mid;
      }
    }
  }
  vec2 a = dsm_node(slot, ij, lo);
  vec2 b = dsm_node(slot, ij, hi);
  float f = b.x > a.x ? clamp((z - a.x) / (b.x - a.x), 0.0, 1.0) : 1.0;
  float v = a.y + f * (b.y - a.y);
  vec2 first = dsm_node(slot, ij, 0);
  if (z <= first.x) {
    v = first.y;
  }
  return clamp(v, 0.0, 1.0);
}

/* core/numerics/deep_shadow.py lookup at x lifted `lift` texels along lift_dir (surfaces). */
float dsm_visibility(int l, vec3 x, vec3 lift_dir, float lift)
{
  int slot = int(texelFetch(shadow_lights, ivec2(6 * l + 5, 0), 0).x);
  float z;
  vec2 win = light_window(l, light_lift(l, x, lift_dir, lift), map_size, z);
  if (bilinear == 0) {
    return dsm_texel(slot, ivec2(floor(win)), z);
  }
  float v;
  TEXEL_BILINEAR(dsm_texel, slot, win, z, v)
  return v;
}

vec3 light_arrival(int l, vec3 x, float u, vec3 lift_dir, float lift, out vec3 to_light)
{
  float dist;
  vec3 E = light_incident(l, x, to_light, dist);
  if (texelFetch(shadow_lights, ivec2(6 * l + 5, 0), 0).x < 0.0) {
    return E * medium_transmittance(x, to_light, dist, light_steps, u); /* no map: marched, unshadowed */
  }
  return E * dsm_visibility(l, x, lift_dir, lift);
}
