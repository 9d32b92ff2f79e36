/* Fragment stage of the slice-based methods (core/methods/slicing.py, core/methods/halfangle.py).
 * Needs common/scene.glsl, common/phase.glsl, common/march.glsl (light_transmittance,
 * opaque_surface, step_weight). The pixel's sample is where its camera ray meets the slice
 * plane dot(x - eye, axis) = slice.x (the same point the numpy core computes from the same
 * ray; the rasterised polygon only decides which pixels the slice covers).
 *
 * PASS_BEHIND: out_radiance = (radiance behind the medium, first opaque hit distance).
 * otherwise, per slice, pass_mode 0 (MULTIPLY blend): out = exp(-sigma_t D) in both targets;
 * pass_mode 1 (ADD blend): out_radiance = premultiplied source, out_transmittance = 0;
 * pass_mode 2 (HALFANGLE, ADD blend, front to back): out_radiance = T x source. */

#ifdef PASS_BEHIND
void main()
{
  vec3 o, r;
  camera_ray(invocation_pixel(ivec2(gl_FragCoord.xy), vec2(0.5)), o, r);
  vec3 normal, albedo;
  float t_hit = opaque_surface(o, r, normal, albedo);
  vec3 behind = scene.background.rgb;
  if (t_hit < INF) {
    vec3 p = o + t_hit * r;
    behind = vec3(0.0);
    int n_lights = int(scene.counts.y);
    for (int l = 0; l < n_lights; l++) {
      vec3 to_light;
      float dist;
      vec3 E = light_incident(l, p, to_light, dist);
      float c = max(dot(normal, to_light), 0.0);
      if (c > 0.0) {
        behind += albedo / PI * E * c * light_transmittance(p, to_light, dist, light_steps, 0.5);
      }
    }
  }
  out_radiance = vec4(behind, t_hit);
}
#else
/* The sample of this pixel on the current slice: false when there is none (outside the
 * box, before the near clip, at or behind the opaque surface). */
bool slice_point(out vec3 x, out vec3 r, out float cos_r)
{
  vec3 o;
  camera_ray(invocation_pixel(ivec2(gl_FragCoord.xy), vec2(0.5)), o, r);
  cos_r = dot(r, axis.xyz);
  float t = (slice.x - dot(o - axis_origin.xyz, axis.xyz)) / cos_r;
  float t_hit = texelFetch(behind_tex, ivec2(gl_FragCoord.xy), 0).a;
  x = o + t * r;
  return abs(cos_r) > 1e-9 && t >= scene.resolution.z && t <= scene.resolution.w && t < t_hit &&
         all(greaterThanEqual(x, scene.bounds_lo.xyz)) && all(lessThanEqual(x, scene.bounds_hi.xyz));
}

/* Light reaching x from light l (W/m^2 before the phase): the light march, or for the
 * half-angle method the light buffer (SLICE_LIGHT_BUFFER, halfangle.glsl). */
vec3 light_at(int l, vec3 x, vec3 to_light, float dist);

void main()
{
  vec3 x, r;
  float cos_r;
  if (!slice_point(x, r, cos_r)) {
    discard;
  }
  int n_media = int(scene.counts.x);
  float dens[MAX_MEDIA];
  vec3 sigma_t = vec3(0.0);
  float total = 0.0;
  for (int m = 0; m < n_media; m++) {
    dens[m] = medium_density(m, x);
    sigma_t += dens[m] * (scene.media[m].sigma_s.rgb + scene.media[m].sigma_a.rgb);
    total += dens[m];
  }
  float step_len = correct != 0 ? slice.y / abs(cos_r) : slice.z;
  if (pass_mode == 0) {
    vec3 keep = exp(-sigma_t * step_len); /* 1 - a */
    out_radiance = vec4(keep, 1.0);
    out_transmittance = vec4(keep, 1.0);
    return;
  }
  vec3 w = step_weight(sigma_t, step_len);
  vec3 s = vec3(0.0);
  if (shading == 0) {
    s = sigma_t * w; /* emission-absorption: s = a */
  }
  else if (total > 0.0) {
    int n_lights = int(scene.counts.y);
    for (int l = 0; l < n_lights; l++) {
      vec3 to_light;
      float dist;
      vec3 E = light_incident(l, x, to_light, dist);
      float cos_theta = dot(to_light, r);
      vec3 coef = vec3(0.0);
      for (int m = 0; m < n_media; m++) {
        coef += dens[m] * henyey_greenstein(cos_theta, scene.media[m].kind.y) * scene.media[m].sigma_s.rgb;
      }
      s += coef * light_at(l, x, to_light, dist) * E;
    }
    s *= w;
  }
#ifdef HALFANGLE
  if (pass_mode == 2) { /* front to back: C += T s, T read from the eye buffer's transmittance */
    s *= texelFetch(eye_t_tex, ivec2(gl_FragCoord.xy), 0).rgb;
  }
#endif
  out_radiance = vec4(s, 0.0);
  out_transmittance = vec4(0.0);
}
#endif
