/* absorption, one pass: the partial optical depth of midpoint samples [i_begin, i_end) of
 * `steps` between the medium's entry and exit (core/numerics/marching.py: t0 + (i + 0.5) dt).
 * Passes add up on the CPU, which then forms L = 1 - T (core/methods/absorption.py), so a long
 * march never exceeds the loop budget of one dispatch.
 * With emits != 0 (a medium emits: core/methods/absorption.py emission_image) the pass also
 * writes into `emitted` the emission of its samples attenuated from the pass's first sample,
 * sum_i exp(-tau_<i) e_i w_i; the CPU multiplies it by the T of the passes before. */
vec3 emission_weight(vec3 sigma_t, float dt)
{
  /* core/methods/raymarch.py step_weight, as gpu_shaders/common/march.glsl computes it */
  vec3 x = sigma_t * dt;
  vec3 series = dt * (1.0 - x * (0.5 - x * (1.0 / 6.0 - x * (1.0 / 24.0))));
  vec3 exact = (1.0 - exp(-x)) / max(sigma_t, vec3(1e-30));
  return mix(series, exact, greaterThan(x, vec3(1e-2)));
}

void main()
{
  ivec2 gid = ivec2(gl_GlobalInvocationID.xy);
  if (gid.x >= int(scene.resolution.x) || gid.y >= int(scene.resolution.y)) {
    return;
  }
  vec3 o, d;
  camera_ray(invocation_pixel(gid, vec2(0.5)), o, d);
  vec2 t = medium_interval(o, d, opaque_hit(o, d));
  float len = max(t.y - t.x, 0.0);
  float dt = len / float(steps);
  vec3 tau = vec3(0.0);
  vec3 L = vec3(0.0);
  if (len > 0.0 && emits == 0) {
    /* the media unrolled for this scene's kinds (common/march.glsl media_densities): on
     * llvmpipe the generic extinction() runs every branch of its per-medium kind switch */
    int n = int(scene.counts.x);
    MediumRay cam_ray[MAX_MEDIA];
    vec3 sigma_t[MAX_MEDIA];
    for (int m = 0; m < MAX_MEDIA; m++) {
      sigma_t[m] = vec3(0.0);
    }
    for (int m = 0; m < n; m++) {
      cam_ray[m] = medium_ray(m, o, d);
      sigma_t[m] = scene.media[m].sigma_s.rgb + scene.media[m].sigma_a.rgb;
    }
    float dens[MAX_MEDIA];
    for (int i = i_begin; i < i_end; i++) {
      media_densities(cam_ray, t.x + (float(i) + 0.5) * dt, dens);
      for (int m = 0; m < n; m++) {
        tau += dens[m] * sigma_t[m];
      }
    }
  }
  if (len > 0.0 && emits != 0) {
    int n = int(scene.counts.x);
    for (int i = i_begin; i < i_end; i++) {
      vec3 x = o + (t.x + (float(i) + 0.5) * dt) * d;
      vec3 sigma_t = vec3(0.0);
      vec3 e = vec3(0.0);
      for (int m = 0; m < n; m++) {
        float dm = medium_density(m, x);
        sigma_t += dm * (scene.media[m].sigma_s.rgb + scene.media[m].sigma_a.rgb);
        e += dm * scene.media[m].emission.rgb;
      }
      L += exp(-tau * dt) * e * emission_weight(sigma_t, dt);
      tau += sigma_t;
    }
  }
  imageStore(result, gid, vec4(tau * dt, 0.0));
  if (emits != 0) {
    imageStore(emitted, gid, vec4(L, 0.0));
  }
}
