/* shadowmap: core/methods/shadowmap.py sample for sample (float32).
 * Push constants: steps, light_steps, pcf, edge_search (bisections, with EDGE_SEARCH defined),
 * stepping (0 uniform, 1 shadow-map space), offset_mode, seed, map_size, threshold, bias (texels),
 * and the pass [i_begin, i_end). Defines: TRACED_EDGES (edges = "traced" or "boxes"), BOX_SHADOWS
 * (edges = "boxes" where it applies; MAX_BOX_SHADOWS), EDGE_SEARCH
 * (edge_search > 0); variants, since on llvmpipe a branch not taken still costs.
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

/* core/numerics/shadow_maps.py lookup: pcf x pcf bilinear comparisons at window `win`, depth z
 * (pcf = 0: the texel under win). */
float shadow_filtered(int slot, vec2 win, float z, int taps)
{
  if (taps <= 0) {
    return shadow_texel_lit(slot, ivec2(floor(win)), z);
  }
  float acc = 0.0;
  for (int b = 0; b < taps; b++) {
    for (int a = 0; a < taps; a++) {
      vec2 p = win - 0.5 + vec2(float(a), float(b)) - 0.5 * float(taps - 1);
      vec2 base = floor(p);
      vec2 f = p - base;
      ivec2 ij = ivec2(base);
      acc += (1.0 - f.x) * (1.0 - f.y) * shadow_texel_lit(slot, ij, z) +
             f.x * (1.0 - f.y) * shadow_texel_lit(slot, ij + ivec2(1, 0), z) +
             (1.0 - f.x) * f.y * shadow_texel_lit(slot, ij + ivec2(0, 1), z) +
             f.x * f.y * shadow_texel_lit(slot, ij + ivec2(1, 1), z);
    }
  }
  return acc / float(taps * taps);
}

#ifdef TRACED_EDGES
/* The nearest opaque hit along o + t d (INF on a miss), as opaque_hit_index: a mesh that is its
 * axis-aligned box (core/methods/shadowmap.py occluder_rows) by its slabs, the triangles only when
 * the ray meets the box of another mesh; only the meshes whose bits are set in `candidates` (the
 * first 32; later ones always). */
float occluder_hit(vec3 o, vec3 d, uint candidates)
{
  float best = INF;
  bool general = false;
  int n = textureSize(occluders, 0).x / 2;
  for (int m = 0; m < n; m++) {
    if (m < 32 && ((candidates >> uint(m)) & 1u) == 0u) {
      continue;
    }
    vec4 lo = texelFetch(occluders, ivec2(2 * m, 0), 0);
    vec3 hi = texelFetch(occluders, ivec2(2 * m + 1, 0), 0).xyz;
    vec2 b = intersect_box(o, d, lo.xyz, hi);
    if (b.y >= max(b.x, 0.0) && b.x < best) {
      if (lo.w > 0.5) {
        float t_box = b.x > 0.0 ? b.x : b.y;
        best = t_box > 0.0 ? min(best, t_box) : best;
      }
      else {
        general = true;
      }
    }
  }
  if (general) {
    int k;
    best = min(best, opaque_hit_index(o, d, k));
  }
  return best;
}

/* The meshes a shadow ray from any point of the camera ray o + t d toward light l can meet: those
 * whose box meets the plane holding the ray and the light (its direction for a sun, its position
 * otherwise), where every such shadow ray lies. */
uint occluder_candidates(int l, vec3 o, vec3 d)
{
  LightData light = scene.lights[l];
  vec3 toward = int(light.kind.x) == LIGHT_SUN ? -light.direction.xyz : light.position.xyz - o;
  vec3 nrm = cross(d, toward);
  float len = length(nrm);
  if (!(len > 1e-9 * max(length(toward), 1e-30))) {
    return 0xffffffffu; /* the ray points at the light: no plane */
  }
  nrm /= len;
  uint bits = 0u;
  int n = min(textureSize(occluders, 0).x / 2, 32);
  for (int m = 0; m < n; m++) {
    vec3 lo = texelFetch(occluders, ivec2(2 * m, 0), 0).xyz;
    vec3 hi = texelFetch(occluders, ivec2(2 * m + 1, 0), 0).xyz;
    vec3 c = 0.5 * (lo + hi), h = 0.5 * (hi - lo);
    if (abs(dot(nrm, c - o)) <= dot(abs(nrm), h) * (1.0 + 1e-4) + 1e-5) {
      bits |= 1u << uint(m);
    }
  }
  return bits;
}
#endif

#ifdef BOX_SHADOWS
/* core/methods/shadowmap.py sun_box_shadows: [t_in, t_out] of the ray o + t d in the shadow of the
 * box [lo, hi] lit from the unit direction l (t_in > t_out: never), by pairing every lower bound on
 * s (o + t d + s l in the box, s >= 0) with every upper one. */
vec2 box_shadow(vec3 o, vec3 d, vec3 l, vec3 lo, vec3 hi)
{
  float t_lo = -INF, t_hi = INF;
  vec2 lower[4], upper[3];
  int nl = 1, nu = 0;
  lower[0] = vec2(0.0);
  for (int k = 0; k < 3; k++) {
    if (abs(l[k]) > 1e-12) {
      vec2 p1 = vec2((lo[k] - o[k]) / l[k], -d[k] / l[k]);
      vec2 p2 = vec2((hi[k] - o[k]) / l[k], -d[k] / l[k]);
      lower[nl] = l[k] > 0.0 ? p1 : p2;
      upper[nu] = l[k] > 0.0 ? p2 : p1;
      nl++;
      nu++;
    }
    else if (abs(d[k]) > 0.0) {
      float ta = (lo[k] - o[k]) / d[k], tb = (hi[k] - o[k]) / d[k];
      t_lo = max(t_lo, min(ta, tb));
      t_hi = min(t_hi, max(ta, tb));
    }
    else if (o[k] < lo[k] || o[k] > hi[k]) {
      t_hi = -INF;
    }
  }
  for (int i = 0; i < nl; i++) {
    for (int j = 0; j < nu; j++) {
      float c = lower[i].y - upper[j].y;
      float r = upper[j].x - lower[i].x;
      if (c > 1e-15) {
        t_hi = min(t_hi, r / c);
      }
      else if (c < -1e-15) {
        t_lo = max(t_lo, r / c);
      }
      else if (r < 0.0) {
        t_hi = -INF;
      }
    }
  }
  return vec2(t_lo, t_hi);
}

/* core/methods/shadowmap.py shadow_pieces: the box shadows of the ray inside t = [t0, t1] as
 * disjoint pieces (sorted by start, each from the largest end before it); their count. */
int box_shadow_pieces(vec3 o, vec3 d, vec2 t, vec3 l, out float lo[MAX_BOX_SHADOWS], out float hi[MAX_BOX_SHADOWS])
{
  int n = min(textureSize(occluders, 0).x / 2, MAX_BOX_SHADOWS);
  for (int m = 0; m < n; m++) {
    vec2 sh = box_shadow(o, d, l, texelFetch(occluders, ivec2(2 * m, 0), 0).xyz,
                         texelFetch(occluders, ivec2(2 * m + 1, 0), 0).xyz);
    float a = max(sh.x, t.x), b = min(sh.y, t.y);
    if (!(b > a)) {
      a = INF;
      b = -INF;
    }
    int j = m;
    while (j > 0 && lo[j - 1] > a) {
      lo[j] = lo[j - 1];
      hi[j] = hi[j - 1];
      j--;
    }
    lo[j] = a;
    hi[j] = b;
  }
  float before = -INF;
  for (int j = 0; j < n; j++) {
    float h = hi[j];
    lo[j] = max(lo[j], before);
    before = max(before, h);
  }
  return n;
}
#endif

/* core/methods/shadowmap.py visibility / light_arrival's V: the map lookup; `lift` moves x along
 * `lift_dir` by that many texels first (surfaces: one texel off along the normal). With edges = 1
 * (traced_edges) a point whose texels under the filter (at least 1 x 1 bilinear) disagree gets the
 * shadow ray traced against the meshes instead (TRACED_EDGES). */
/* The map's filtered visibility at window win and depth zq of light l (info: its shadow_lights
 * row 5) for the point q, with TRACED_EDGES the traced test where the texels disagree. */
float map_visibility(int l, vec4 info, vec2 win, float zq, vec3 q, uint candidates)
{
  int slot = int(info.x);
  float z = zq - bias * info.y * (info.z > 0.5 ? max(zq, 0.0) : 1.0);
  float v = shadow_filtered(slot, win, z, pcf);
#ifdef TRACED_EDGES
  float band = pcf >= 1 ? v : shadow_filtered(slot, win, z, 1);
  if (band > 0.0 && band < 1.0) {
    vec3 to_light;
    float dist;
    light_incident(l, q, to_light, dist);
    v = occluder_hit(q, to_light, candidates) < dist * (1.0 - 1e-7) ? 0.0 : 1.0;
  }
#endif
  return v;
}

float shadow_visibility(int l, vec3 x, vec3 lift_dir, float lift)
{
  vec4 info = texelFetch(shadow_lights, ivec2(6 * l + 5, 0), 0);
  if (info.x < 0.0) {
    return 1.0;
  }
  float zq;
  vec3 q = light_lift(l, x, lift_dir, lift);
  vec2 win = light_window(l, q, map_size, zq);
  return map_visibility(l, info, win, zq, q, 0xffffffffu);
}

/* Light l's map along the camera ray o + t d: clip coordinates and depth are affine in t, so
 * a lookup at t costs the map's fetches only (the edge search's many lookups per step). */
struct ShadowLine {
  vec4 c0, dc, info;
  float z0, dz;
  uint candidates; /* occluder_candidates with TRACED_EDGES */
};

ShadowLine shadow_line(int l, vec3 o, vec3 d)
{
  ShadowLine s;
  s.info = texelFetch(shadow_lights, ivec2(6 * l + 5, 0), 0);
  mat4 vp = mat4(texelFetch(shadow_lights, ivec2(6 * l, 0), 0), texelFetch(shadow_lights, ivec2(6 * l + 1, 0), 0),
                 texelFetch(shadow_lights, ivec2(6 * l + 2, 0), 0), texelFetch(shadow_lights, ivec2(6 * l + 3, 0), 0));
  vec4 row = texelFetch(shadow_lights, ivec2(6 * l + 4, 0), 0);
  s.c0 = vp * vec4(o, 1.0);
  s.dc = vp * vec4(d, 0.0);
  s.z0 = dot(row.xyz, o) + row.w;
  s.dz = dot(row.xyz, d);
  s.candidates = 0xffffffffu;
#ifdef TRACED_EDGES
  if (s.info.x >= 0.0) {
    s.candidates = occluder_candidates(l, o, d);
  }
#endif
  return s;
}

/* shadow_visibility(l, o + t d) through the line */
float line_visibility(ShadowLine s, int l, vec3 o, vec3 d, float t)
{
  if (s.info.x < 0.0) {
    return 1.0;
  }
  vec4 c = s.c0 + t * s.dc;
  return map_visibility(l, s.info, (c.xy / c.w * 0.5 + 0.5) * float(map_size), s.z0 + t * s.dz, o + t * d,
                        s.candidates);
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

/* E T of light l at x without the map's visibility (the march's edge search weighs V itself). */
vec3 light_unshadowed(int l, vec3 x, float u, out vec3 to_light)
{
  float dist;
  vec3 E = light_incident(l, x, to_light, dist);
  return E * medium_transmittance(x, to_light, dist, light_steps, u);
}

/* core/methods/shadowmap.py edge_weights: where V crosses the mean of its ends in [lo, hi]
 * (edge_search bisections), or t_none when the ends agree. */
float edge_cut(ShadowLine sl, int l, vec3 o, vec3 d, float lo, float hi, float v_lo, float v_hi, float t_none)
{
  if (abs(v_hi - v_lo) <= 1e-6) {
    return t_none;
  }
  float level = 0.5 * (v_lo + v_hi);
  for (int j = 0; j < edge_search; j++) {
    float mid = 0.5 * (lo + hi);
    float vm = line_visibility(sl, l, o, d, mid);
    if ((vm - level) * (v_hi - v_lo) > 0.0) {
      hi = mid;
    }
    else {
      lo = mid;
    }
  }
  return 0.5 * (lo + hi);
}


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
#ifdef BOX_SHADOWS
    float piece_lo[MAX_BOX_SHADOWS], piece_hi[MAX_BOX_SHADOWS];
    int n_pieces = box_shadow_pieces(o, d, t, -scene.lights[0].direction.xyz, piece_lo, piece_hi);
#endif
#if defined(EDGE_SEARCH) && !defined(CUSTOM_ARRIVAL)
    /* light 0's map along the ray, and V at the end of the last step (its next step's start) */
    ShadowLine line0 = shadow_line(0, o, d);
    float carry0 = -1.0;
#endif
    for (int i = i_begin; i < min(i_end, n); i++) {
      if (max3(T) < threshold) {
        break; /* early termination */
      }
      float ti = t_of(min((float(i) + u) / nf, 1.0), t, w0, w1);
      float ta_i = t_of(float(i) / nf, t, w0, w1);
      float dt = t_of(float(i + 1) / nf, t, w0, w1) - ta_i;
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
        vec3 plain = step_weight(sigma_t, dt);
        for (int l = 0; l < n_lights; l++) {
          vec3 to_light;
          vec3 arriving;
          vec3 w = plain;
#ifdef BOX_SHADOWS
          if (l == 0) { /* light 0 (a sun) shadowed by the boxes in closed form */
            arriving = light_unshadowed(l, x, u, to_light);
            float tb_i = ta_i + dt;
            for (int p = 0; p < n_pieces; p++) {
              float pa = clamp(piece_lo[p], ta_i, tb_i), pb = clamp(piece_hi[p], ta_i, tb_i);
              if (pb > pa) {
                w -= step_weight(sigma_t, pb - ta_i) - step_weight(sigma_t, pa - ta_i);
              }
            }
            w = max(w, vec3(0.0)); /* fully shadowed: no rounding below 0 */
          }
          else
#endif
          {
#if defined(EDGE_SEARCH) && !defined(CUSTOM_ARRIVAL)
          {
            arriving = light_unshadowed(l, x, u, to_light);
            float tb_i = ta_i + dt;
            ShadowLine sl = line0;
            if (l > 0) {
              sl = shadow_line(l, o, d);
            }
            float va = l == 0 && carry0 >= 0.0 ? carry0 : line_visibility(sl, l, o, d, ta_i);
            float vt = line_visibility(sl, l, o, d, ti);
            float vb = line_visibility(sl, l, o, d, tb_i);
            if (l == 0) {
              carry0 = vb;
            }
            float e1 = edge_cut(sl, l, o, d, ta_i, ti, va, vt, ti);
            float e2 = edge_cut(sl, l, o, d, ti, tb_i, vt, vb, ti);
            /* piece [p, q] = W(q) - W(p), W(s) = step_weight over [ta_i, s]; W(tb_i) = plain */
            vec3 w1 = step_weight(sigma_t, e1 - ta_i);
            vec3 w2 = step_weight(sigma_t, e2 - ta_i);
            w = va * w1 + vt * (w2 - w1) + vb * (plain - w2);
          }
#else
          arriving = light_arrival(l, x, u, vec3(0.0), 0.0, to_light);
#endif
          }
          float cos_theta = dot(to_light, d);
          vec3 coef = vec3(0.0);
          for (int m = 0; m < n_media; m++) {
            coef += dens[m] * henyey_greenstein(cos_theta, scene.media[m].kind.y) * scene.media[m].sigma_s.rgb;
          }
          S += coef * arriving * w;
        }
        L += T * S;
        T *= exp(-sigma_t * dt);
      }
#if defined(EDGE_SEARCH) && !defined(CUSTOM_ARRIVAL)
      else {
        carry0 = -1.0; /* no V looked up at this step's end */
      }
#endif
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
