/* Shared pieces of the single-scattering marchers (core/methods/raymarch.py, core/methods/analytic.py).
 * Needs common/scene.glsl (pcg_hash, unit_float, intersect_box, extinction, scene block),
 * and, for opaque_surface, a sampler `surface_albedo` (1 x triangles, RGBA: albedo rgb). */
#define OFFSET_MIDPOINT 0
#define OFFSET_WHITE 1
#define OFFSET_BLUE 2
#define OFFSET_IGN 3
#define BLUE_SIZE 32
#define PI 3.141592653589793

/* Pixel (column, row from the top) of an invocation, in the full image when this one is a
 * crop (scene.tile): the index core/numerics/noise.py hashes. */
ivec2 pixel_from_top(ivec2 gid)
{
  return ivec2(gid.x + int(scene.tile.x), int(scene.tile.y) + int(scene.resolution.y) - 1 - gid.y);
}

/* core/numerics/noise.py ign, operation by operation in float32 (precise: no fused multiply-add). */
float ign_offset(ivec2 pix, int seed)
{
  precise float x = float(pix.x + 5 * seed);
  precise float y = float(pix.y + 7 * seed);
  precise float a = x * 0.06711056;
  precise float b = y * 0.00583715;
  precise float inner = a + b;
  precise float fi = inner - floor(inner);
  precise float outer = 52.9829189 * fi;
  return outer - floor(outer);
}

/* core/numerics/noise.py pixel_offsets: the offset u of sample i at t0 + (i + u) dt.
 * blue_tile: the 32x32 tile of core/numerics/noise.py blue_noise_tile (R channel). */
float pixel_offset(ivec2 pix, int mode, int seed, sampler2D blue_tile)
{
  if (mode == OFFSET_WHITE) {
    uint idx = uint(pix.y) * uint(scene.tile.z) + uint(pix.x);
    return unit_float(pcg_hash(idx ^ pcg_hash(uint(seed))));
  }
  if (mode == OFFSET_BLUE) {
    ivec2 c = ivec2((pix.x + 3 * seed) % BLUE_SIZE, (pix.y + 11 * seed) % BLUE_SIZE);
    return texelFetch(blue_tile, c, 0).r;
  }
  if (mode == OFFSET_IGN) {
    return ign_offset(pix, seed);
  }
  return 0.5;
}

/* core/methods/raymarch.py step_weight: (1 - exp(-sigma_t dt)) / sigma_t per channel, a series
 * below sigma_t dt = 1e-2 where float32 1 - exp(-x) would cancel. */
vec3 step_weight(vec3 sigma_t, float dt)
{
  vec3 x = sigma_t * dt;
  vec3 series = dt * (1.0 - x * (0.5 - x * (1.0 / 6.0 - x * (1.0 / 24.0))));
  vec3 exact = (1.0 - exp(-x)) / max(sigma_t, vec3(1e-30));
  return mix(series, exact, greaterThan(x, vec3(1e-2)));
}

/* step_weight of one channel (the same numbers as each channel of step_weight). */
float step_weight1(float sigma_t, float dt)
{
  float x = sigma_t * dt;
  float series = dt * (1.0 - x * (0.5 - x * (1.0 / 6.0 - x * (1.0 / 24.0))));
  float exact = (1.0 - exp(-x)) / max(sigma_t, 1e-30);
  return x > 1e-2 ? exact : series;
}

/* A ray in one medium's sampling space, set up once per ray: grids march in texture
 * coordinates (uvw = o + t d, voxel centres at (index + 0.5) / size, as sample_grid), the
 * other kinds in world space. density_along(m, r, t) equals medium_density(m, x + t dir)
 * without reading the medium's transform from the uniform block at every sample (4x
 * faster light marching on llvmpipe). */
struct MediumRay {
  vec3 o;
  vec3 d;
  int kind;
};

MediumRay medium_ray(int m, vec3 x, vec3 dir)
{
  MediumRay r;
  r.kind = int(scene.media[m].kind.x);
  if (r.kind == KIND_GRID) {
    mat4 w2i = scene.media[m].world_to_index;
    vec3 size = scene.media[m].grid_size.xyz;
    r.o = ((w2i * vec4(x, 1.0)).xyz + 0.5) / size;
    r.d = (mat3(w2i) * dir) / size;
  }
  else {
    r.o = x;
    r.d = dir;
  }
  return r;
}

#ifdef MEDIA_COUNT
/* A variant compiled for one list of media kinds: MEDIA_COUNT and MEDIUM<m>_KIND (the
 * KIND_* codes of scene_types.glsl) are defines (gpu_shaders/raymarch.py). The media are
 * unrolled by the preprocessor: each grid is read from its own sampler along its
 * texture-space ray and the analytic fields call their own density_<kind>
 * (common/scene.glsl), with no per-sample branch: on llvmpipe every branch of an if-chain
 * costs as if taken. The same sums as the generic versions below. */
#if MEDIA_COUNT > 0
#  if MEDIUM0_KIND == KIND_GRID
#    define DENSITY0(RAY, T) texture(grid0, RAY.o + (T) * RAY.d).r
#  elif MEDIUM0_KIND == KIND_BOX
#    define DENSITY0(RAY, T) density_box(0, RAY.o + (T) * RAY.d)
#  elif MEDIUM0_KIND == KIND_SPHERE
#    define DENSITY0(RAY, T) density_sphere(0, RAY.o + (T) * RAY.d)
#  elif MEDIUM0_KIND == KIND_NOISE
#    define DENSITY0(RAY, T) density_noise(0, RAY.o + (T) * RAY.d)
#  else
#    define DENSITY0(RAY, T) medium_density(0, RAY.o + (T) * RAY.d)
#  endif
#endif
#if MEDIA_COUNT > 1
#  if MEDIUM1_KIND == KIND_GRID
#    define DENSITY1(RAY, T) texture(grid1, RAY.o + (T) * RAY.d).r
#  elif MEDIUM1_KIND == KIND_BOX
#    define DENSITY1(RAY, T) density_box(1, RAY.o + (T) * RAY.d)
#  elif MEDIUM1_KIND == KIND_SPHERE
#    define DENSITY1(RAY, T) density_sphere(1, RAY.o + (T) * RAY.d)
#  elif MEDIUM1_KIND == KIND_NOISE
#    define DENSITY1(RAY, T) density_noise(1, RAY.o + (T) * RAY.d)
#  else
#    define DENSITY1(RAY, T) medium_density(1, RAY.o + (T) * RAY.d)
#  endif
#endif
#if MEDIA_COUNT > 2
#  if MEDIUM2_KIND == KIND_GRID
#    define DENSITY2(RAY, T) texture(grid2, RAY.o + (T) * RAY.d).r
#  elif MEDIUM2_KIND == KIND_BOX
#    define DENSITY2(RAY, T) density_box(2, RAY.o + (T) * RAY.d)
#  elif MEDIUM2_KIND == KIND_SPHERE
#    define DENSITY2(RAY, T) density_sphere(2, RAY.o + (T) * RAY.d)
#  elif MEDIUM2_KIND == KIND_NOISE
#    define DENSITY2(RAY, T) density_noise(2, RAY.o + (T) * RAY.d)
#  else
#    define DENSITY2(RAY, T) medium_density(2, RAY.o + (T) * RAY.d)
#  endif
#endif
#if MEDIA_COUNT > 3
#  if MEDIUM3_KIND == KIND_GRID
#    define DENSITY3(RAY, T) texture(grid3, RAY.o + (T) * RAY.d).r
#  elif MEDIUM3_KIND == KIND_BOX
#    define DENSITY3(RAY, T) density_box(3, RAY.o + (T) * RAY.d)
#  elif MEDIUM3_KIND == KIND_SPHERE
#    define DENSITY3(RAY, T) density_sphere(3, RAY.o + (T) * RAY.d)
#  elif MEDIUM3_KIND == KIND_NOISE
#    define DENSITY3(RAY, T) density_noise(3, RAY.o + (T) * RAY.d)
#  else
#    define DENSITY3(RAY, T) medium_density(3, RAY.o + (T) * RAY.d)
#  endif
#endif

/* dens[m] at distance t along the camera ray (cam_ray from medium_ray(m, o, d)). */
#define CAMERA_DENSITY(M, DENSITY) dens[M] = DENSITY(cam_ray[M], t);
void media_densities(MediumRay cam_ray[MAX_MEDIA], float t, out float dens[MAX_MEDIA])
{
#if MEDIA_COUNT > 0
  CAMERA_DENSITY(0, DENSITY0)
#endif
#if MEDIA_COUNT > 1
  CAMERA_DENSITY(1, DENSITY1)
#endif
#if MEDIA_COUNT > 2
  CAMERA_DENSITY(2, DENSITY2)
#endif
#if MEDIA_COUNT > 3
  CAMERA_DENSITY(3, DENSITY3)
#endif
}

/* core/methods/raymarch.py light_transmittance, medium by medium (the generic version below
 * says how). */
#define LIGHT_OPTICAL_DEPTH(M, DENSITY) \
  { \
    MediumRay r = medium_ray(M, x, to_light); \
    float acc = 0.0; \
    for (int j = 0; j < steps; j++) { \
      acc += DENSITY(r, ta + (float(j) + u) * dt); \
    } \
    tau += acc * (scene.media[M].sigma_s.rgb + scene.media[M].sigma_a.rgb); \
  }
vec3 light_transmittance(vec3 x, vec3 to_light, float dist, int steps, float u)
{
  vec2 t = intersect_box(x, to_light, scene.bounds_lo.xyz, scene.bounds_hi.xyz);
  float ta = max(t.x, 0.0);
  float tb = min(t.y, dist);
  if (!(tb > ta)) {
    return vec3(1.0);
  }
  float dt = (tb - ta) / float(steps);
  vec3 tau = vec3(0.0);
#if MEDIA_COUNT > 0
  LIGHT_OPTICAL_DEPTH(0, DENSITY0)
#endif
#if MEDIA_COUNT > 1
  LIGHT_OPTICAL_DEPTH(1, DENSITY1)
#endif
#if MEDIA_COUNT > 2
  LIGHT_OPTICAL_DEPTH(2, DENSITY2)
#endif
#if MEDIA_COUNT > 3
  LIGHT_OPTICAL_DEPTH(3, DENSITY3)
#endif
  return exp(-tau * dt);
}
#ifdef PHASE_KINDS
/* sum over the media of dens[m] p_m(c) sigma_s,m with each medium's phase kind compiled in
 * (PHASE<m>_KIND, gpu_shaders/raymarch.py define_phases; needs common/phase.glsl): on
 * llvmpipe phase_eval's if-chain over the kinds costs a third of a raymarch sample. */
#define SCATTER_TERM(M, KIND) \
  coef += dens[M] * phase_of_kind(KIND, scene.media[M].phase, scene.media[M].kind.y, c) * scene.media[M].sigma_s.rgb;
vec3 scatter_coef(float dens[MAX_MEDIA], int n_media, float c)
{
  vec3 coef = vec3(0.0);
#if MEDIA_COUNT > 0
  SCATTER_TERM(0, PHASE0_KIND)
#endif
#if MEDIA_COUNT > 1
  SCATTER_TERM(1, PHASE1_KIND)
#endif
#if MEDIA_COUNT > 2
  SCATTER_TERM(2, PHASE2_KIND)
#endif
#if MEDIA_COUNT > 3
  SCATTER_TERM(3, PHASE3_KIND)
#endif
  return coef;
}

/* scatter_coef in two halves, for a cosine c that is the same at every sample of a ray (a
 * sun's): phase_factors(c) = p_m(c) sigma_s,m per medium, once per ray, then per sample
 * coef_of(dens, q) = sum over the media of dens[m] q[m]. */
#define PHASE_FACTOR(M, KIND) \
  q[M] = phase_of_kind(KIND, scene.media[M].phase, scene.media[M].kind.y, c) * scene.media[M].sigma_s.rgb;
void phase_factors(float c, out vec3 q[MAX_MEDIA])
{
#if MEDIA_COUNT > 0
  PHASE_FACTOR(0, PHASE0_KIND)
#endif
#if MEDIA_COUNT > 1
  PHASE_FACTOR(1, PHASE1_KIND)
#endif
#if MEDIA_COUNT > 2
  PHASE_FACTOR(2, PHASE2_KIND)
#endif
#if MEDIA_COUNT > 3
  PHASE_FACTOR(3, PHASE3_KIND)
#endif
}

vec3 coef_of(float dens[MAX_MEDIA], vec3 q[MAX_MEDIA])
{
  vec3 coef = vec3(0.0);
  for (int m = 0; m < MEDIA_COUNT; m++) { /* a constant count: unrolled */
    coef += dens[m] * q[m];
  }
  return coef;
}
#endif
#else
/* The generic versions, for any media the scene block holds. */
float density_along(int m, MediumRay r, float t)
{
  if (r.kind == KIND_GRID) {
    vec3 uvw = r.o + t * r.d;
    if (m == 0) return texture(grid0, uvw).r;
    if (m == 1) return texture(grid1, uvw).r;
    if (m == 2) return texture(grid2, uvw).r;
    return texture(grid3, uvw).r;
  }
  return medium_density(m, r.o + t * r.d);
}

/* core/methods/raymarch.py light_transmittance: midpoint-offset march of `steps` samples on the
 * part of the light ray from x inside the media box, up to `dist` (the light). The sum
 * runs medium by medium (the same sum as extinction() sample by sample). */
vec3 light_transmittance(vec3 x, vec3 to_light, float dist, int steps, float u)
{
  vec2 t = intersect_box(x, to_light, scene.bounds_lo.xyz, scene.bounds_hi.xyz);
  float ta = max(t.x, 0.0);
  float tb = min(t.y, dist);
  if (!(tb > ta)) {
    return vec3(1.0);
  }
  float dt = (tb - ta) / float(steps);
  vec3 tau = vec3(0.0);
  int n = int(scene.counts.x);
  for (int m = 0; m < n; m++) {
    MediumRay r = medium_ray(m, x, to_light);
    float acc = 0.0;
    for (int j = 0; j < steps; j++) {
      acc += density_along(m, r, ta + (float(j) + u) * dt);
    }
    tau += acc * (scene.media[m].sigma_s.rgb + scene.media[m].sigma_a.rgb);
  }
  return exp(-tau * dt);
}

/* dens[m] at distance t along the camera ray (cam_ray from medium_ray(m, o, d)). */
void media_densities(MediumRay cam_ray[MAX_MEDIA], float t, out float dens[MAX_MEDIA])
{
  int n = int(scene.counts.x);
  for (int m = 0; m < n; m++) {
    dens[m] = density_along(m, cam_ray[m], t);
  }
}
#endif

/* core/numerics/marching.py surface_hit: nearest opaque hit (INF on a miss), its unit normal turned
 * toward the ray's origin, its diffuse albedo and the triangle's index best_k (-1 on a miss;
 * scene.glsl opaque_hit_index). */
float opaque_surface_k(vec3 o, vec3 d, out vec3 normal, out vec3 albedo, out int best_k)
{
  float best = opaque_hit_index(o, d, best_k);
  normal = vec3(0.0);
  albedo = vec3(0.0);
  if (best_k >= 0) {
    vec3 a = texelFetch(triangles, ivec2(3 * best_k, 0), 0).xyz;
    vec3 e1 = texelFetch(triangles, ivec2(3 * best_k + 1, 0), 0).xyz - a;
    vec3 e2 = texelFetch(triangles, ivec2(3 * best_k + 2, 0), 0).xyz - a;
    normal = normalize(cross(e1, e2));
    normal = dot(normal, d) >= 0.0 ? -normal : normal;
    albedo = texelFetch(surface_albedo, ivec2(best_k, 0), 0).rgb;
  }
  return best;
}

float opaque_surface(vec3 o, vec3 d, out vec3 normal, out vec3 albedo)
{
  int best_k;
  return opaque_surface_k(o, d, normal, albedo, best_k);
}

float max3(vec3 v)
{
  return max(max(v.x, v.y), v.z);
}
