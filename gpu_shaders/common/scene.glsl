/* Scene queries shared by every shader family; each mirrors a function of core/.
 * Needs: uniform block `scene` (SceneData), samplers grid0..grid3 and `triangles`. */
#define INF 1.0e30

/* core/model/camera.py Camera.pixel_to_direction: pixel coordinates with row 0 at the top. */
void camera_ray(vec2 pixel_from_top, out vec3 o, out vec3 d)
{
  o = scene.cam_origin.xyz;
  d = normalize(pixel_from_top.x * scene.pix_col0.xyz + pixel_from_top.y * scene.pix_col1.xyz +
                scene.pix_col2.xyz);
}

/* The pixel this invocation shades, with row 0 at the top (GL's row 0 is the bottom), in
 * the full image when this one is a crop (scene.tile; integers, so exact as before). */
vec2 invocation_pixel(ivec2 gid, vec2 offset)
{
  ivec2 pix = ivec2(gid.x + int(scene.tile.x), int(scene.tile.y) + int(scene.resolution.y) - 1 - gid.y);
  return vec2(pix) + offset;
}

/* core/model/geometry.py intersect_aabb: (t_enter, t_exit). */
vec2 intersect_box(vec3 o, vec3 d, vec3 lo, vec3 hi)
{
  vec3 inv = 1.0 / d;
  vec3 t0 = (lo - o) * inv;
  vec3 t1 = (hi - o) * inv;
  vec3 tmin = min(t0, t1);
  vec3 tmax = max(t0, t1);
  return vec2(max(max(tmin.x, tmin.y), tmin.z), min(min(tmax.x, tmax.y), tmax.z));
}

/* core/model/geometry.py intersect_triangles: nearest two-sided hit (INF on a miss) and the
 * index of the triangle hit (-1 on a miss). */
float opaque_hit_index(vec3 o, vec3 d, out int hit)
{
  float best = INF;
  hit = -1;
  int n = int(scene.counts.z);
  for (int k = 0; k < n; k++) {
    vec3 a = texelFetch(triangles, ivec2(3 * k, 0), 0).xyz;
    vec3 e1 = texelFetch(triangles, ivec2(3 * k + 1, 0), 0).xyz - a;
    vec3 e2 = texelFetch(triangles, ivec2(3 * k + 2, 0), 0).xyz - a;
    vec3 p = cross(d, e2);
    float det = dot(p, e1);
    if (abs(det) <= 1e-12) {
      continue;
    }
    float inv = 1.0 / det;
    vec3 s = o - a;
    float u = dot(s, p) * inv;
    vec3 q = cross(s, e1);
    float v = dot(d, q) * inv;
    float t = dot(q, e2) * inv;
    if (u >= 0.0 && v >= 0.0 && u + v <= 1.0 && t > 1e-7 && t < best) {
      best = t;
      hit = k;
    }
  }
  return best;
}

float opaque_hit(vec3 o, vec3 d)
{
  int hit;
  return opaque_hit_index(o, d, hit);
}

/* core/model/scene.py Scene.medium_interval. */
vec2 medium_interval(vec3 o, vec3 d, float t_far)
{
  vec2 t = intersect_box(o, d, scene.bounds_lo.xyz, scene.bounds_hi.xyz);
  t.x = max(t.x, scene.resolution.z);
  t.y = min(min(t.y, scene.resolution.w), t_far);
  return t;
}

float sample_grid(int slot, vec3 index_coord, vec3 size)
{
  vec3 uvw = (index_coord + 0.5) / size; /* voxel centres at integer indices */
  if (slot == 0) return texture(grid0, uvw).r;
  if (slot == 1) return texture(grid1, uvw).r;
  if (slot == 2) return texture(grid2, uvw).r;
  return texture(grid3, uvw).r;
}

/* core/numerics/noise.py pcg_hash: PCG-RXS-M-XS on uint32, bit for bit. */
uint pcg_hash(uint v)
{
  uint state = v * 747796405u + 2891336453u;
  uint word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
  return (word >> 22u) ^ word;
}

/* core/numerics/noise.py unit_float: top 24 bits, exact in float32. */
float unit_float(uint h)
{
  return float(h >> 8u) * (1.0 / 16777216.0);
}

/* core/numerics/noise.py value_noise: fractal value noise in [0, 1], p in lattice units. */
float value_noise(vec3 p, int seed, int octaves)
{
  float total = 0.0, amp = 1.0, amp_sum = 0.0;
  for (int o = 0; o < octaves; o++) {
    vec3 q = p * float(1 << o);
    vec3 fi = floor(q);
    vec3 f = q - fi;
    f = f * f * (3.0 - 2.0 * f);
    ivec3 i = ivec3(fi);
    uint hs = pcg_hash(uint(seed + o));
    float acc = 0.0;
    for (int dz = 0; dz < 2; dz++) {
      uint hz = pcg_hash(uint(i.z + dz) ^ hs);
      float wz = dz == 1 ? f.z : 1.0 - f.z;
      for (int dy = 0; dy < 2; dy++) {
        uint hy = pcg_hash(uint(i.y + dy) ^ hz);
        float wy = dy == 1 ? f.y : 1.0 - f.y;
        for (int dx = 0; dx < 2; dx++) {
          float wx = dx == 1 ? f.x : 1.0 - f.x;
          acc += wx * wy * wz * unit_float(pcg_hash(uint(i.x + dx) ^ hy));
        }
      }
    }
    total += amp * acc;
    amp_sum += amp;
    amp *= 0.5;
  }
  return total / amp_sum;
}

/* core/model/media.py BoxDensity.sample */
float density_box(int i, vec3 x)
{
  return all(greaterThanEqual(x, scene.media[i].lo.xyz)) && all(lessThanEqual(x, scene.media[i].hi.xyz)) ?
             scene.media[i].kind.z : 0.0;
}

/* core/model/media.py SphereDensity.sample */
float density_sphere(int i, vec3 x)
{
  vec4 sp = scene.media[i].sphere;
  vec3 r = x - sp.xyz;
  float q = dot(r, r) / (sp.w * sp.w);
  float w = scene.media[i].kind.w;
  if (w > 0.0) {
    return scene.media[i].kind.z * pow(clamp(1.0 - q, 0.0, 1.0), w);
  }
  return q <= 1.0 ? scene.media[i].kind.z : 0.0;
}

/* core/model/media.py NoiseDensity.sample */
float density_noise(int i, vec3 x)
{
  if (!(all(greaterThanEqual(x, scene.media[i].lo.xyz)) && all(lessThanEqual(x, scene.media[i].hi.xyz)))) {
    return 0.0;
  }
  vec4 sp = scene.media[i].sphere;
  float n = value_noise((x - scene.media[i].lo.xyz) / sp.x, int(sp.y), int(sp.z));
  return scene.media[i].kind.z * clamp((n - sp.w) / (1.0 - sp.w), 0.0, 1.0);
}

/* core/model/media.py: BoxDensity, SphereDensity, NoiseDensity, VoxelGrid .sample. Fields are read
 * in place: copying MediumData (11 vec4) per call halved llvmpipe's speed. */
float medium_density(int i, vec3 x)
{
  int kind = int(scene.media[i].kind.x);
  if (kind == KIND_BOX) {
    return density_box(i, x);
  }
  if (kind == KIND_SPHERE) {
    return density_sphere(i, x);
  }
  if (kind == KIND_NOISE) {
    return density_noise(i, x);
  }
  vec3 p = (scene.media[i].world_to_index * vec4(x, 1.0)).xyz;
  return sample_grid(i, p, scene.media[i].grid_size.xyz);
}

/* core/model/scene.py Scene.extinction: total sigma_t (1/m). */
vec3 extinction(vec3 x)
{
  vec3 s = vec3(0.0);
  int n = int(scene.counts.x);
  for (int i = 0; i < n; i++) {
    s += medium_density(i, x) * (scene.media[i].sigma_s.rgb + scene.media[i].sigma_a.rgb);
  }
  return s;
}

/* core/model/lights.py ._falloff: a spot's cone (Cycles' smoothstep edge), 1 for other lights. */
float light_falloff(int i, vec3 to_light)
{
  LightData l = scene.lights[i];
  float falloff = 1.0;
  if (int(l.kind.x) == LIGHT_SPOT) {
    float t = dot(-to_light, l.direction.xyz) - l.kind.y;
    if (l.kind.z > 0.0) {
      float s = clamp(t / l.kind.z, 0.0, 1.0);
      falloff = t > 0.0 ? s * s * (3.0 - 2.0 * s) : 0.0;
    }
    else {
      falloff = t > 0.0 ? 1.0 : 0.0;
    }
  }
  if (int(l.kind.x) == LIGHT_AREA_POINT) {
    falloff = max(-dot(to_light, l.direction.xyz), 0.0); /* AreaPointLight._falloff */
  }
  return falloff;
}

/* core/model/lights.py .incident: irradiance at x before attenuation; to_light is unit. */
vec3 light_incident(int i, vec3 x, out vec3 to_light, out float dist)
{
  LightData l = scene.lights[i];
  int kind = int(l.kind.x);
  if (kind == LIGHT_SUN) {
    to_light = -l.direction.xyz;
    dist = INF;
    return l.radiance.rgb;
  }
  vec3 v = l.position.xyz - x;
  dist = length(v);
  float safe = max(dist, 1e-12);
  to_light = v / safe;
  return l.radiance.rgb * (light_falloff(i, to_light) / (safe * safe));
}
