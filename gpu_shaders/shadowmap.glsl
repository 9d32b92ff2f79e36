/* shadowmap: core/methods/shadowmap.py sample for sample (float32).
 * Push constants: steps, light_steps, pcf, stepping (0 uniform, 1 shadow-map space),
 * offset_mode, seed, map_size, threshold, bias (texels), and the pass [i_begin, i_end).
 * Samplers: shadow_atlas (R32F, light slot s in columns [s map_size, (s + 1) map_size),
 * linear depth in metres, 1e30 where empty; gpu_shaders/shadow_map_raster.py),
 * shadow_lights (RGBA32F, 6 texels per light: the 4 columns of its view-projection, its
 * depth row (z = row.xyz . x + row.w), and (atlas slot or -1, texel size, 1 for a
 * perspective map, 0)), blue_tile, surface_albedo.
 * Long marches run in passes carrying L and T in state_l / state_t (as raymarch.glsl). */

float shadow_texel_lit(int slot, ivec2 ij, float z)
{
  if (ij.x < 0 || ij.y < 0 || ij.x >= map_size || ij.y >= map_size) {
    return 1.0;
  }
  float stored = texelFetch(shadow_atlas, ivec2(slot * map_size + ij.x, ij.y), 0).r;
  return z <= stored ? 1.0 : 0.0;
}

/* core/numerics/shadow_maps.py lookup; `lift` moves x along `lift_dir` by that many texels first
 * (surfaces: one texel off along the normal). */
float shadow_visibility(int l, vec3 x, vec3 lift_dir, float lift)
{
  vec4 info = texelFetch(shadow_lights, ivec2(6 * l + 5, 0), 0);
  if (info.x < 0.0) {
    return 1.0;
  }
  int slot = int(info.x);
  float zq;
  vec2 win = light_window(l, light_lift(l, x, lift_dir, lift), map_size, zq);
  float z = zq - bias * info.y * (info.z > 0.5 ? max(zq, 0.0) : 1.0);
  if (pcf <= 0) {
    return shadow_texel_lit(slot, ivec2(floor(win)), z);
  }
  float acc = 0.0;
  for (int b = 0; b < pcf; b++) {
    for (int a = 0; a < pcf; a++) {
      vec2 p = win - 0.5 + vec2(float(a), float(b)) - 0.5 * float(pcf - 1);
      vec2 base = floor(p);
      vec2 f = p - base;
      ivec2 ij = ivec2(base);
      acc += (1.0 - f.x) * (1.0 - f.y) * shadow_texel_lit(slot, ij, z) +
             f.x * (1.0 - f.y) * shadow_texel_lit(slot, ij + ivec2(1, 0), z) +
             (1.0 - f.x) * f.y * shadow_texel_lit(slot, ij + ivec2(0, 1), z) +
             f.x * f.y * shadow_texel_lit(slot, ij + ivec2(1, 1), z);
    }
  }
  return acc / float(pcf * pcf);
}

/* core/methods/shadowmap.py medium_transmittance: boxes in closed form, the rest marched. */
#ifdef MEDIA_COUNT
/* The variant's media unrolled (MEDIA_COUNT, MEDIUM<m>_KIND and DENSITY<m> of
 * common/march.glsl): no per-sample branch. */
#define MEDIUM_SIGMA_T(M) (scene.media[M].sigma_s.rgb + scene.media[M].sigma_a.rgb)
#define BOX_OPTICAL_DEPTH(M) \
  { \
    vec2 b = intersect_box(x, to_light, scene.media[M].lo.xyz, scene.media[M].hi.xyz); \
    tau += scene.media[M].kind.z * max(min(b.y, tb) - max(b.x, ta), 0.0) * MEDIUM_SIGMA_T(M); \
  }
#define MARCHED_OPTICAL_DEPTH(M, DENSITY) \
  { \
    MediumRay r = medium_ray(M, x, to_light); \
    float acc = 0.0; \
    for (int j = 0; j < nsteps; j++) { \
      acc += DENSITY(r, ta + (float(j) + u) * dt); \
    } \
    tau += acc * dt * MEDIUM_SIGMA_T(M); \
  }
vec3 medium_transmittance(vec3 x, vec3 to_light, float dist, int nsteps, float u)
{
  vec2 t = intersect_box(x, to_light, scene.bounds_lo.xyz, scene.bounds_hi.xyz);
  float ta = max(t.x, 0.0);
  float tb = min(t.y, dist);
  if (!(tb > ta)) {
    return vec3(1.0);
  }
  float dt = (tb - ta) / float(nsteps);
  vec3 tau = vec3(0.0);
#if MEDIA_COUNT > 0
#  if MEDIUM0_KIND == KIND_BOX
  BOX_OPTICAL_DEPTH(0)
#  else
  MARCHED_OPTICAL_DEPTH(0, DENSITY0)
#  endif
#endif
#if MEDIA_COUNT > 1
#  if MEDIUM1_KIND == KIND_BOX
  BOX_OPTICAL_DEPTH(1)
#  else
  MARCHED_OPTICAL_DEPTH(1, DENSITY1)
#  endif
#endif
#if MEDIA_COUNT > 2
#  if MEDIUM2_KIND == KIND_BOX
  BOX_OPTICAL_DEPTH(2)
#  else
  MARCHED_OPTICAL_DEPTH(2, DENSITY2)
#  endif
#endif
#if MEDIA_COUNT > 3
#  if MEDIUM3_KIND == KIND_BOX
  BOX_OPTICAL_DEPTH(3)
#  else
  MARCHED_OPTICAL_DEPTH(3, DENSITY3)
#  endif
#endif
  return exp(-tau);
}
#else
/* The generic version, for any media the scene block holds. */
vec3 medium_transmittance(vec3 x, vec3 to_light, float dist, int nsteps, float u)
{
  vec2 t = intersect_box(x, to_light, scene.bounds_lo.xyz, scene.bounds_hi.xyz);
  float ta = max(t.x, 0.0);
  float tb = min(t.y, dist);
  if (!(tb > ta)) {
    return vec3(1.0);
  }
  float dt = (tb - ta) / float(nsteps);
  vec3 tau = vec3(0.0);
  int n = int(scene.counts.x);
  for (int m = 0; m < n; m++) {
    vec3 st = scene.media[m].sigma_s.rgb + scene.media[m].sigma_a.rgb;
    if (int(scene.media[m].kind.x) == KIND_BOX) {
      vec2 b = intersect_box(x, to_light, scene.media[m].lo.xyz, scene.media[m].hi.xyz);
      tau += scene.media[m].kind.z * max(min(b.y, tb) - max(b.x, ta), 0.0) * st;
    }
    else {
      MediumRay r = medium_ray(m, x, to_light);
      float acc = 0.0;
      for (int j = 0; j < nsteps; j++) {
        acc += density_along(m, r, ta + (float(j) + u) * dt);
      }
      tau += acc * dt * st;
    }
  }
  return exp(-tau);
}
#endif

#ifndef CUSTOM_ARRIVAL
/* E V T of light l at x (core/methods/shadowmap.py light_arrival); dsm.glsl and tfm.glsl define their own. */
vec3 light_arrival(int l, vec3 x, float u, vec3 lift_dir, float lift, out vec3 to_light)
{
  float dist;
  vec3 E = light_incident(l, x, to_light, dist);
  return E * medium_transmittance(x, to_light, dist, light_steps, u) * shadow_visibility(l, x, lift_dir, lift);
}
#endif

/* The distance at map-space parameter s of the camera segment (core/methods/shadowmap.py
 * camera_samples; w0 = w1 = 1 is uniform in t). */
float t_of(float s, vec2 t, float w0, float w1)
{
  return ((1.0 - s) * t.x / w0 + s * t.y / w1) / ((1.0 - s) / w0 + s / w1);
}

void main()
{
  ivec2 gid = ivec2(gl_GlobalInvocationID.xy);
  if (gid.x >= int(scene.resolution.x) || gid.y >= int(scene.resolution.y)) {
    return;
  }
  ivec2 pix = pixel_from_top(gid);
  float u = pixel_offset(pix, offset_mode, seed, blue_tile);
  vec3 o, d;
  camera_ray(vec2(pix) + 0.5, o, d);
  vec3 normal, albedo;
  float t_hit = opaque_surface(o, d, normal, albedo);
  vec2 t = medium_interval(o, d, t_hit);
  int n_media = int(scene.counts.x);
  int n_lights = int(scene.counts.y);
  vec3 L = vec3(0.0);
  vec3 T = vec3(1.0);
  if (i_begin > 0) {
    L = imageLoad(state_l, gid).rgb;
    T = imageLoad(state_t, gid).rgb;
  }
  MediumRay cam_ray[MAX_MEDIA];
  for (int m = 0; m < n_media; m++) {
    cam_ray[m] = medium_ray(m, o, d);
  }
  if (t.y > t.x) {
    /* samples per ray and the perspective-correct map of the first shadowed light */
    int n = steps;
    float w0 = 1.0, w1 = 1.0;
    int l0 = -1;
    for (int l = n_lights - 1; l >= 0; l--) {
      if (texelFetch(shadow_lights, ivec2(6 * l + 5, 0), 0).x >= 0.0) {
        l0 = l;
      }
    }
    if (stepping == 1 && l0 >= 0) {
      mat4 vp = mat4(texelFetch(shadow_lights, ivec2(6 * l0, 0), 0), texelFetch(shadow_lights, ivec2(6 * l0 + 1, 0), 0),
                     texelFetch(shadow_lights, ivec2(6 * l0 + 2, 0), 0), texelFetch(shadow_lights, ivec2(6 * l0 + 3, 0), 0));
      vec4 ca = vp * vec4(o + max(t.x, 0.0) * d, 1.0);
      vec4 cb = vp * vec4(o + t.y * d, 1.0);
      if (ca.w > 1e-9 && cb.w > 1e-9) {
        vec2 span = (cb.xy / cb.w - ca.xy / ca.w) * 0.5 * float(map_size);
        n = int(clamp(ceil(length(span)), 1.0, float(steps)));
        w0 = ca.w;
        w1 = cb.w;
      }
    }
    float nf = float(n);
    for (int i = i_begin; i < min(i_end, n); i++) {
      if (max3(T) < threshold) {
        break; /* early termination */
      }
      float ti = t_of(min((float(i) + u) / nf, 1.0), t, w0, w1);
      float dt = t_of(float(i + 1) / nf, t, w0, w1) - t_of(float(i) / nf, t, w0, w1);
      vec3 x = o + ti * d;
      float dens[MAX_MEDIA];
      media_densities(cam_ray, ti, dens);
      vec3 sigma_t = vec3(0.0);
      bool any_scatter = false;
      for (int m = 0; m < n_media; m++) {
        sigma_t += dens[m] * (scene.media[m].sigma_s.rgb + scene.media[m].sigma_a.rgb);
        any_scatter = any_scatter || dens[m] > 0.0;
      }
      if (any_scatter) {
        vec3 S = vec3(0.0);
        for (int l = 0; l < n_lights; l++) {
          vec3 to_light;
          vec3 arriving = light_arrival(l, x, u, vec3(0.0), 0.0, to_light);
          float cos_theta = dot(to_light, d);
          vec3 coef = vec3(0.0);
          for (int m = 0; m < n_media; m++) {
            coef += dens[m] * henyey_greenstein(cos_theta, scene.media[m].kind.y) * scene.media[m].sigma_s.rgb;
          }
          S += coef * arriving;
        }
        L += T * S * step_weight(sigma_t, dt);
        T *= exp(-sigma_t * dt);
      }
    }
  }
  if (i_end < steps) {
    imageStore(state_l, gid, vec4(L, 0.0));
    imageStore(state_t, gid, vec4(T, 0.0));
    return;
  }
  vec3 behind = scene.background.rgb;
  if (t_hit < INF) {
    vec3 p = o + t_hit * d;
    behind = vec3(0.0);
    for (int l = 0; l < n_lights; l++) {
      vec3 to_light;
      vec3 arriving = light_arrival(l, p, u, normal, 1.0, to_light);
      float c = max(dot(normal, to_light), 0.0);
      behind += albedo / PI * arriving * c;
    }
  }
  imageStore(result, gid, vec4(L + T * behind, 1.0 - (T.r + T.g + T.b) / 3.0));
}
