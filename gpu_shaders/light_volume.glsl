/* Light-transmittance volumes for raymarch.glsl (compiled before it with LIGHT_VOLUME defined):
 * core/numerics/light_volume.py lookup, one hardware-filtered fetch per sample.
 * Samplers: light_volume (R16F 3D, linear, clamp to edge: light slot s holds slices
 * [s S, (s + 1) S) along z, S = light_slices; texel (i, j) of the light's map in x, y),
 * the uniform block lv_rows (vec4, gpu_shaders/light_volume.py MAX_ROWS): row l < LV_HEADER,
 * light l's header (first entry or -1, 1 for a point light's cube of six entries, faces
 * +x -x +y -y +z -z); then 7 rows per entry e at LV_HEADER + 7 e: the 4 columns of its view-projection, its depth row
 * (z = row.xyz . x + row.w), (slot, z0, z1, S) and (texel size, 1 for a perspective map,
 * slice width in metres, number of slots stacked in z); no push constants (raymarch.glsl's
 * already fill the 128 bytes every GPU guarantees).
 * Along a camera ray o + t d a sun's or spot's lookup coordinates are set up once
 * (light_volume_ray): the clip coordinates and the slice coordinate are affine in t, so a
 * sample costs a multiply-add, a divide and the filtered fetch instead of 9 texel reads and
 * a 4x4 transform. The kinds of lookup the scene needs are defines (LV_HAS_MARCH: a light
 * without a volume, LV_HAS_CUBE: a point light's cube, LV_HAS_ALONG: a sun or spot;
 * gpu_shaders/light_volume.py defines): llvmpipe runs every branch of an if as if taken,
 * so a lookup that also compiled in the light march and the cube's face choice cost as much
 * as 40 light-march steps. With LV_ORTHO (every sun's or spot's volume is a sun's,
 * orthographic: w = 1 exactly) the map coordinates along the ray are affine, st = st0 + t dst,
 * without the divide and the test of w. */
#define LV_HEADER 8
#define LV_MARCH 0 /* no volume: the light march */
#define LV_ALONG 1 /* a sun's or spot's volume, coordinates affine along the ray */
#define LV_CUBE 2 /* a point light's cube: the face chosen per sample */

/* T toward light l at x (lifted off the opaque step along `normal` when it is non-zero);
 * the light march of common/march.glsl for a light without a volume. */
vec3 light_volume_transmittance(int l, vec3 x, vec3 to_light, float dist, float u, vec3 normal)
{
  vec4 head = lv_rows[l];
#if LV_HAS_MARCH
  if (head.x < 0.0) {
    return light_transmittance(x, to_light, dist, light_steps, u);
  }
#endif
  int e = int(head.x);
#if LV_HAS_CUBE
  if (head.y > 0.5) {
    /* core/numerics/shadow_maps.py cube_face: the dominant axis of x - light, + on ties */
    vec3 r = x - scene.lights[l].position.xyz;
    vec3 a = abs(r);
    e += (a.x >= a.y && a.x >= a.z) ? (r.x < 0.0 ? 1 : 0) : (a.y >= a.z ? (r.y < 0.0 ? 3 : 2) : (r.z < 0.0 ? 5 : 4));
  }
#endif
  int b = LV_HEADER + 7 * e;
  vec4 info = lv_rows[b + 5];
  vec4 row = lv_rows[b + 4];
  vec4 lift = lv_rows[b + 6];
  vec3 q = x;
  if (dot(normal, normal) > 0.0) {
    float texel_at_x = lift.x * (lift.y > 0.5 ? max(dot(row.xyz, x) + row.w, 0.0) : 1.0);
    q = x + normal * texel_at_x + to_light * lift.z;
  }
  mat4 vp = mat4(lv_rows[b], lv_rows[b + 1],
                 lv_rows[b + 2], lv_rows[b + 3]);
  vec4 c = vp * vec4(q, 1.0);
  if (!(c.w > 1e-9)) {
    return vec3(1.0); /* behind a spot light: outside the map */
  }
  vec2 st = c.xy / c.w * 0.5 + 0.5;
  if (any(lessThan(st, vec2(0.0))) || any(greaterThan(st, vec2(1.0)))) {
    return vec3(1.0);
  }
  float slices = info.w;
  float fz = clamp((dot(row.xyz, q) + row.w - info.y) / (info.z - info.y) * (slices - 1.0), 0.0, slices - 1.0);
  float w = (info.x * slices + 0.5 + fz) / (lift.w * slices);
  return vec3(texture(light_volume, vec3(st, w)).r);
}

/* Light l's lookup along the camera ray o + t d (see the top). */
struct LightVolumeRay {
  vec4 c0; /* clip coordinates at t = 0 (LV_ORTHO: xy the map coordinates st at t = 0) */
  vec4 dc; /* and their change per unit t */
  vec2 fz; /* slice coordinate before the clamp: fz.x + t fz.y */
  vec3 w; /* texture z = w.x + w.y clamp(fz, 0, w.z) */
  int mode; /* LV_MARCH, LV_ALONG or LV_CUBE */
};

LightVolumeRay light_volume_ray(int l, vec3 o, vec3 d)
{
  LightVolumeRay r;
  vec4 head = lv_rows[l];
  r.mode = head.x < 0.0 ? LV_MARCH : (head.y > 0.5 ? LV_CUBE : LV_ALONG);
  int b = LV_HEADER + 7 * max(int(head.x), 0);
  mat4 vp = mat4(lv_rows[b], lv_rows[b + 1],
                 lv_rows[b + 2], lv_rows[b + 3]);
  vec4 row = lv_rows[b + 4];
  vec4 info = lv_rows[b + 5];
  float slots = lv_rows[b + 6].w;
  float slices = info.w;
  r.c0 = vp * vec4(o, 1.0);
  r.dc = vp * vec4(d, 0.0);
#if LV_ORTHO
  r.c0.xy = r.c0.xy * 0.5 + 0.5;
  r.dc.xy = r.dc.xy * 0.5;
#endif
  float scale = (slices - 1.0) / (info.z - info.y);
  r.fz = vec2((dot(row.xyz, o) + row.w - info.y) * scale, dot(row.xyz, d) * scale);
  r.w = vec3((info.x * slices + 0.5) / (slots * slices), 1.0 / (slots * slices), slices - 1.0);
  return r;
}

/* T toward light l at the camera ray's sample x = o + t d: light_volume_transmittance for
 * a point in the medium, from the ray's set-up coordinates. */
vec3 light_volume_along(LightVolumeRay r, int l, float t, vec3 x, vec3 to_light, float dist, float u)
{
#if LV_HAS_MARCH
#  if LV_HAS_CUBE || LV_HAS_ALONG
  if (r.mode == LV_MARCH)
#  endif
  {
    return light_transmittance(x, to_light, dist, light_steps, u);
  }
#endif
#if LV_HAS_CUBE
#  if LV_HAS_ALONG
  if (r.mode == LV_CUBE)
#  endif
  {
    return light_volume_transmittance(l, x, to_light, dist, u, vec3(0.0));
  }
#endif
#if LV_HAS_ALONG
#  if LV_ORTHO
  vec2 st = r.c0.xy + t * r.dc.xy;
#  else
  vec4 c = r.c0 + t * r.dc;
  if (!(c.w > 1e-9)) {
    return vec3(1.0); /* behind a spot light: outside the map */
  }
  vec2 st = c.xy / c.w * 0.5 + 0.5;
#  endif
  if (any(lessThan(st, vec2(0.0))) || any(greaterThan(st, vec2(1.0)))) {
    return vec3(1.0);
  }
  float fz = clamp(r.fz.x + t * r.fz.y, 0.0, r.w.z);
  return vec3(texture(light_volume, vec3(st, r.w.x + r.w.y * fz)).r);
#endif
}
