/* raymarch: single scattering with light marching; core/methods/raymarch.py, sample for sample.
 * Push constants: steps, light_steps, offset_mode, seed, threshold, skip, rect_origin, macro_lo,
 * macro_cell, macro_dims, equi_mask (bit l: light l is sampled equiangularly), and the
 * pass: phase_light (-1: the evenly spaced march; l: light l's equiangular samples),
 * samples [i_begin, i_end) of that phase, first_pass, last_pass.
 * Samplers: macro (max sigma_t per cell), occupied (texels 0, 1: the corners of the box
 * around the macro grid's non-empty cells, gpu_shaders/raymarch.py occupied_box), blue_tile,
 * surface_albedo. With skip on, the evenly spaced march runs only the samples from one
 * before the ray enters that box to one after it leaves (every other sample lies in an
 * empty cell: density 0, no change to L or T), so a ray that misses the medium costs no
 * iterations and one that crosses it none for the empty cells before and after.
 * One dispatch marches a slice of the samples, carrying L and T in the images state_l and
 * state_t, and the equiangular march's optical depth in state_e (llvmpipe ends a loop after
 * about 65535 iterations per invocation, counting nested loops, so long marches are split
 * into passes; gpu_shaders/raymarch.py sizes them).
 * The pass with last_pass != 0 adds the background (the `environment` image when
 * has_environment != 0) or the shaded surface into `result`.
 * With LIGHT_VOLUME defined (light_transmittance = dsm | tfm) the light's transmittance is
 * light_volume.glsl's lookup (lights without a volume keep the light march).
 * llvmpipe runs the body of every `if` (and the first pass of every loop) whether or not a
 * lane takes it, so what a scene does not need is compiled out (gpu_shaders/raymarch.py
 * variant): HAS_MESHES 0 (no opaque hit, no surface shading), HAS_ENVIRONMENT 0 (the
 * world's colour), SINGLE_PASS 1 (one dispatch: no state images), HAS_EMISSION 0, and
 * SUN_LIGHTS n > 0 when the n lights are all suns: their direction, irradiance and each
 * medium's phase factor p(c) sigma_s are the same at every sample of a camera ray, so they
 * are set up once per ray (common/march.glsl phase_factors) instead of per sample;
 * GREY_MEDIA 1 when every medium's sigma_s and sigma_a are grey (the same in r, g and b):
 * the step's extinction, weight and attenuation in one channel, the same numbers. */

#ifdef LIGHT_VOLUME
#  define LIGHT_T(L, X, TO_LIGHT, DIST, U, NORMAL) light_volume_transmittance(L, X, TO_LIGHT, DIST, U, NORMAL)
/* at a camera-ray sample: the coordinates set up per ray (light_volume_ray) */
#  define LIGHT_T_ALONG(RAY, L, T, X, TO_LIGHT, DIST, U) light_volume_along(RAY, L, T, X, TO_LIGHT, DIST, U)
#else
#  define LIGHT_T(L, X, TO_LIGHT, DIST, U, NORMAL) light_transmittance(X, TO_LIGHT, DIST, light_steps, U)
#  define LIGHT_T_ALONG(RAY, L, T, X, TO_LIGHT, DIST, U) light_transmittance(X, TO_LIGHT, DIST, light_steps, U)
#endif

/* core/model/world_light.py EnvironmentMap.radiance: bilinear at pixel centres, u wrapping,
 * rows clamped; row 0 (texel row 0) is the top, the zenith. */
vec3 environment_radiance(vec3 d)
{
  ivec2 size = textureSize(environment, 0);
  vec3 n = normalize(d);
  float u = fract(0.5 - atan(n.y, n.x) / (2.0 * PI));
  float row = acos(clamp(n.z, -1.0, 1.0)) / PI * float(size.y) - 0.5;
  float col = u * float(size.x) - 0.5;
  float r0 = floor(row);
  float c0 = floor(col);
  float fr = row - r0;
  float fc = col - c0;
  int ra = clamp(int(r0), 0, size.y - 1);
  int rb = clamp(int(r0) + 1, 0, size.y - 1);
  int ca = int(mod(c0, float(size.x)));
  int cb = int(mod(c0 + 1.0, float(size.x)));
  vec3 top = mix(texelFetch(environment, ivec2(ca, ra), 0).rgb, texelFetch(environment, ivec2(cb, ra), 0).rgb, fc);
  vec3 bottom = mix(texelFetch(environment, ivec2(ca, rb), 0).rgb, texelFetch(environment, ivec2(cb, rb), 0).rgb, fc);
  return mix(top, bottom, fr);
}

#ifndef PHASE_KINDS
/* sum over the media of dens[m] p_m(c) sigma_s,m (common/march.glsl's version compiles the
 * phase kinds in) */
vec3 scatter_coef(float dens[MAX_MEDIA], int n_media, float c)
{
  vec3 coef = vec3(0.0);
  for (int m = 0; m < n_media; m++) {
    coef += dens[m] * phase_eval(scene.media[m].phase, scene.media[m].kind.y, c) * scene.media[m].sigma_s.rgb;
  }
  return coef;
}
#endif

#if SUN_LIGHTS
/* a sun seen from a camera ray: its direction, irradiance and phase_factors (see the top) */
struct SunRay {
  vec3 to_light;
  vec3 E;
  vec3 q[MAX_MEDIA];
};
#endif

ivec3 macro_cell_of(vec3 x)
{
  ivec3 c = ivec3(floor((x - macro_lo.xyz) / macro_cell.xyz));
  return clamp(c, ivec3(0), ivec3(macro_dims.xyz) - 1);
}

/* core/methods/raymarch.py equiangular_in_scattering, samples [i_begin, i_end) of light l
 * (core/numerics/equiangular.py): theta_k = theta_a + (k + u) dtheta, t_k = delta + b tan
 * theta_k, weight dtheta (b^2 + (t_k - delta)^2) / b; tau_e, the optical depth to the last
 * sample (midpoint rule on the gaps, sub-divided), carries over between passes. */
#define EQUI_SUB_CAP 8 /* core/numerics/equiangular.py SUB_CAP */
vec3 equiangular_march(vec3 o, vec3 d, vec2 t, float u, int l, MediumRay cam_ray[MAX_MEDIA], int n_media,
                       inout vec3 tau_e)
{
  vec3 rel = scene.lights[l].position.xyz - o;
  float delta = dot(rel, d);
  float b = max(length(rel - delta * d), 1e-6); /* equiangular.B_MIN */
  float th_a = atan((t.x - delta) / b);
  float th_b = atan((t.y - delta) / b);
  float dth = (th_b - th_a) / float(steps);
  float h_even = max((t.y - t.x) / float(steps), 1e-30);
  float t_prev = i_begin == 0 ? t.x : delta + b * tan(th_a + (float(i_begin - 1) + u) * dth);
  vec3 L = vec3(0.0);
#ifdef LIGHT_VOLUME
  LightVolumeRay lv_ray = light_volume_ray(l, o, d);
#endif
  for (int k = i_begin; k < i_end; k++) {
    float tk = delta + b * tan(th_a + (float(k) + u) * dth);
    float dens[MAX_MEDIA];
    /* equiangular.gap_optical_depth: min(ceil(gap / h), SUB_CAP) midpoints on the gap */
    float gap = tk - t_prev;
    int n_sub = int(clamp(ceil(gap / h_even), 1.0, float(EQUI_SUB_CAP)));
    float sub = gap / float(n_sub);
    for (int j = 0; j < n_sub; j++) {
      media_densities(cam_ray, t_prev + (float(j) + 0.5) * sub, dens);
      vec3 sigma_t = vec3(0.0);
      for (int m = 0; m < n_media; m++) {
        sigma_t += dens[m] * (scene.media[m].sigma_s.rgb + scene.media[m].sigma_a.rgb);
      }
      tau_e += sigma_t * sub;
    }
    t_prev = tk;
    vec3 Tk = exp(-tau_e);
    if (max3(Tk) < threshold) {
      tau_e = vec3(INF); /* early termination, as the evenly spaced march, in later passes too */
      break;
    }
    media_densities(cam_ray, tk, dens);
    bool any_scatter = false;
    for (int m = 0; m < n_media; m++) {
      any_scatter = any_scatter || dens[m] > 0.0;
    }
    if (any_scatter) {
      vec3 x = o + tk * d;
      vec3 to_light;
      float dist;
      vec3 E = light_incident(l, x, to_light, dist);
      float cos_theta = dot(to_light, d);
      vec3 coef = scatter_coef(dens, n_media, cos_theta);
      float s = tk - delta;
      float w = dth * (b * b + s * s) / b;
      L += Tk * coef * E * LIGHT_T_ALONG(lv_ray, l, tk, x, to_light, dist, u) * w;
    }
  }
  return L;
}

void main()
{
  /* the dispatch covers the rectangle from rect_origin (gpu_shaders/raymarch.py screen_rect) */
  ivec2 gid = ivec2(gl_GlobalInvocationID.xy) + rect_origin;
  if (gid.x >= int(scene.resolution.x) || gid.y >= int(scene.resolution.y)) {
    return;
  }
  ivec2 pix = pixel_from_top(gid);
  float u = pixel_offset(pix, offset_mode, seed, blue_tile);
  vec3 o, d;
  camera_ray(vec2(pix) + 0.5, o, d);
  vec3 normal, albedo;
#if HAS_MESHES
  float t_hit = opaque_surface(o, d, normal, albedo);
#else
  float t_hit = INF;
#endif
  vec2 t = medium_interval(o, d, t_hit);
#ifdef MEDIA_COUNT
  const int n_media = MEDIA_COUNT; /* loops over the media unrolled */
#else
  int n_media = int(scene.counts.x);
#endif
  int n_lights = int(scene.counts.y);
  vec3 L = vec3(0.0);
  vec3 T = vec3(1.0);
  vec3 tau_e = vec3(0.0);
#if !SINGLE_PASS
  if (first_pass == 0) {
    L = imageLoad(state_l, gid).rgb;
    T = imageLoad(state_t, gid).rgb;
  }
  if (phase_light >= 0 && i_begin > 0) {
    tau_e = imageLoad(state_e, gid).rgb;
  }
#endif
  MediumRay cam_ray[MAX_MEDIA];
  for (int m = 0; m < n_media; m++) {
    cam_ray[m] = medium_ray(m, o, d);
  }
#if HAS_EQUIANGULAR /* 0 when no light is sampled equiangularly: llvmpipe would run it masked */
  if (t.y > t.x && phase_light >= 0) {
    L += equiangular_march(o, d, t, u, phase_light, cam_ray, n_media, tau_e);
  }
#endif
  if (t.y > t.x && phase_light < 0) {
#ifdef LIGHT_VOLUME
    /* LV_LIGHTS (= n_lights, at most LV_HEADER) is a define: the loops over the lights
     * unrolled, the array indexed by constants */
    LightVolumeRay lv_rays[LV_LIGHTS];
    for (int l = 0; l < LV_LIGHTS; l++) {
      lv_rays[l] = light_volume_ray(l, o, d);
    }
#endif
#if SUN_LIGHTS
    SunRay suns[SUN_LIGHTS];
    for (int l = 0; l < SUN_LIGHTS; l++) {
      float dist;
      suns[l].E = light_incident(l, o, suns[l].to_light, dist);
      phase_factors(dot(suns[l].to_light, d), suns[l].q);
    }
#endif
    vec3 inv_d = 1.0 / d;
    vec3 cell_far = mix(vec3(0.0), macro_cell.xyz, greaterThanEqual(inv_d, vec3(0.0)));
    float dt = (t.y - t.x) / float(steps);
    int i = i_begin;
    int i_stop = i_end;
    if (skip != 0) {
      /* the samples i with t.x + (i + u) dt inside the occupied box, one more each side */
      vec2 occ = intersect_box(o, d, texelFetch(occupied, ivec2(0, 0), 0).xyz, texelFetch(occupied, ivec2(1, 0), 0).xyz);
      float f0 = clamp((occ.x - t.x) / dt - u, -1.0, float(steps) + 1.0);
      float f1 = clamp((occ.y - t.x) / dt - u, -2.0, float(steps) + 1.0);
      i = max(i, int(ceil(f0)) - 1);
      i_stop = occ.y >= occ.x ? min(i_stop, int(floor(f1)) + 2) : i;
    }
    while (i < i_stop) {
      if (max3(T) < threshold) {
        break; /* early termination */
      }
      float ti = t.x + (float(i) + u) * dt;
      vec3 x = o + ti * d;
      if (skip != 0) {
        ivec3 c = macro_cell_of(x);
        if (texelFetch(macro, c, 0).r <= 0.0) {
          /* empty cell: jump to the first sample past its exit (same sample grid) */
          /* intersect_box(o, d, clo, clo + cell).y: the exit is the far corner's planes */
          vec3 clo = macro_lo.xyz + vec3(c) * macro_cell.xyz;
          vec3 t_far = (clo + cell_far - o) * inv_d;
          float t_exit = min(min(t_far.x, t_far.y), t_far.z);
          int j = int(ceil((t_exit - t.x) / dt - u));
          i = max(i + 1, j);
          continue;
        }
      }
      float dens[MAX_MEDIA];
      media_densities(cam_ray, ti, dens);
#if GREY_MEDIA
      float sigma_t = 0.0; /* every medium's sigma_t the same in r, g, b: one channel */
      bool any_scatter = false;
      for (int m = 0; m < n_media; m++) {
        sigma_t += dens[m] * (scene.media[m].sigma_s.r + scene.media[m].sigma_a.r);
        any_scatter = any_scatter || dens[m] > 0.0;
      }
#else
      vec3 sigma_t = vec3(0.0);
      bool any_scatter = false;
      for (int m = 0; m < n_media; m++) {
        sigma_t += dens[m] * (scene.media[m].sigma_s.rgb + scene.media[m].sigma_a.rgb);
        any_scatter = any_scatter || dens[m] > 0.0;
      }
#endif
      if (any_scatter) {
        vec3 S = vec3(0.0); /* in-scattering plus emission (core/numerics/marching.py emitted) */
#if HAS_EMISSION
        for (int m = 0; m < n_media; m++) {
          S += dens[m] * scene.media[m].emission.rgb;
        }
#endif
#if SUN_LIGHTS
        for (int l = 0; l < SUN_LIGHTS; l++) {
          vec3 coef = coef_of(dens, suns[l].q);
          S += coef * suns[l].E * LIGHT_T_ALONG(lv_rays[l], l, ti, x, suns[l].to_light, INF, u);
        }
#else
#ifdef LIGHT_VOLUME
        for (int l = 0; l < LV_LIGHTS; l++) {
#else
        for (int l = 0; l < n_lights; l++) {
#endif
#if HAS_EQUIANGULAR
          if ((equi_mask & (1 << l)) != 0) {
            continue; /* its own equiangular samples (phase_light == l) */
          }
#endif
          vec3 to_light;
          float dist;
          vec3 E = light_incident(l, x, to_light, dist);
          float cos_theta = dot(to_light, d);
          vec3 coef = scatter_coef(dens, n_media, cos_theta);
          S += coef * E * LIGHT_T_ALONG(lv_rays[l], l, ti, x, to_light, dist, u);
        }
#endif
#if GREY_MEDIA
        L += T * S * step_weight1(sigma_t, dt);
#else
        L += T * S * step_weight(sigma_t, dt);
#endif
        T *= exp(-sigma_t * dt);
      }
      i++;
    }
  }
#if !SINGLE_PASS
  if (last_pass == 0) {
    imageStore(state_l, gid, vec4(L, 0.0));
    imageStore(state_t, gid, vec4(T, 0.0));
    imageStore(state_e, gid, vec4(tau_e, 0.0));
    return;
  }
#endif
#if HAS_ENVIRONMENT
  vec3 behind = environment_radiance(d);
#else
  vec3 behind = scene.background.rgb;
#endif
#if HAS_MESHES
  if (t_hit < INF) {
    vec3 p = o + t_hit * d;
    behind = vec3(0.0);
    for (int l = 0; l < n_lights; l++) {
      vec3 to_light;
      float dist;
      vec3 E = light_incident(l, p, to_light, dist);
      float c = max(dot(normal, to_light), 0.0);
      if (c > 0.0) {
        behind += albedo / PI * E * c * LIGHT_T(l, p, to_light, dist, u, normal);
      }
    }
  }
#endif
  imageStore(result, gid, vec4(L + T * behind, 1.0 - (T.r + T.g + T.b) / 3.0));
}
