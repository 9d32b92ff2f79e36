/* precomputed: Bruneton 2017 table builds, one compute kernel per step, selected by a
 * define (KERNEL_TRANSMITTANCE, KERNEL_DIRECT_IRRADIANCE, KERNEL_SINGLE, KERNEL_DENSITY,
 * KERNEL_INDIRECT_IRRADIANCE, KERNEL_MULTIPLE). The same steps, equations, quadratures and
 * table parameterisation as core/sky/bruneton.py (read its docstrings for the maths);
 * up to 4 wavelengths per dispatch (one per channel). Tables are read with texelFetch and
 * explicit bilinear / trilinear weights (clamp to edge), exactly as the numpy sample2d /
 * sample3d, so both paths interpolate alike. Lengths in metres. */

#define PI 3.14159265358979

float safe_sqrt(float a) { return sqrt(max(a, 0.0)); }
float clamp_cosine(float mu) { return clamp(mu, -1.0, 1.0); }
float clamp_radius(float r) { return clamp(r, atm.radii.x, atm.radii.y); }

float layer_density(float h, float width_unused, float exp_term, float exp_scale, float lin, float cst)
{
  return exp_term * exp(exp_scale * h) + lin * h + cst;
}

/* Profiles p = 0 (Rayleigh), 1 (Mie), 2 (ozone): vec4 a = (lower.width, lower.exp_term,
 * lower.exp_scale, lower.linear), b = (lower.constant, upper.exp_term, upper.exp_scale,
 * upper.linear), c = (upper.constant, ...). */
float profile_density(int p, float h)
{
  vec4 a = atm.profiles[3 * p], b = atm.profiles[3 * p + 1], c = atm.profiles[3 * p + 2];
  float v = (h < a.x) ? layer_density(h, a.x, a.y, a.z, a.w, b.x) : layer_density(h, 0.0, b.y, b.z, b.w, c.x);
  return clamp(v, 0.0, 1.0);
}

float distance_to_top(float r, float mu)
{
  return max(-r * mu + safe_sqrt(r * r * (mu * mu - 1.0) + atm.radii.y * atm.radii.y), 0.0);
}
float distance_to_bottom(float r, float mu)
{
  return max(-r * mu - safe_sqrt(r * r * (mu * mu - 1.0) + atm.radii.x * atm.radii.x), 0.0);
}
bool ray_intersects_ground(float r, float mu)
{
  return mu < 0.0 && r * r * (mu * mu - 1.0) + atm.radii.x * atm.radii.x >= 0.0;
}
float distance_to_nearest(float r, float mu, bool ground)
{
  return ground ? distance_to_bottom(r, mu) : distance_to_top(r, mu);
}
float coord_from_unit(float x, float n) { return 0.5 / n + x * (1.0 - 1.0 / n); }
float unit_from_coord(float u, float n) { return (u - 0.5 / n) / (1.0 - 1.0 / n); }

/* ray_nodes: node i of 0..n (n even), clustered towards the ray's lowest point */
float ray_node(float r, float mu, float d_max, int n, int i)
{
  float t_c = clamp(-r * mu, 0.0, d_max);
  int h = max(n / 2, 1);
  if (i <= h) {
    float s = float(i) / float(h);
    return t_c * (1.0 - (1.0 - s) * (1.0 - s));
  }
  float s = float(i - h) / float(h);
  return t_c + (d_max - t_c) * s * s;
}
int ray_node_count(int n) { return 2 * max(n / 2, 1); } /* intervals */

vec4 exp_segment(vec4 fa, vec4 fb, float dt)
{
  vec4 e;
  for (int k = 0; k < 4; k++) {
    float ratio = fb[k] / fa[k];
    bool ok = fa[k] > 1e-30 && fb[k] > 1e-30 && abs(ratio - 1.0) > 1e-4;
    e[k] = ok ? (fb[k] - fa[k]) / log(ratio) : 0.5 * (fa[k] + fb[k]);
  }
  return e * dt;
}

/* ---- lookups with explicit weights (clamp to edge) */
vec4 sample2d(sampler2D tex, vec2 size, float u, float v)
{
  float x = u * size.x - 0.5, y = v * size.y - 0.5;
  float x0 = floor(x), y0 = floor(y);
  float fx = x - x0, fy = y - y0;
  int xa = clamp(int(x0), 0, int(size.x) - 1), xb = clamp(int(x0) + 1, 0, int(size.x) - 1);
  int ya = clamp(int(y0), 0, int(size.y) - 1), yb = clamp(int(y0) + 1, 0, int(size.y) - 1);
  return (texelFetch(tex, ivec2(xa, ya), 0) * (1.0 - fx) + texelFetch(tex, ivec2(xb, ya), 0) * fx) * (1.0 - fy) +
         (texelFetch(tex, ivec2(xa, yb), 0) * (1.0 - fx) + texelFetch(tex, ivec2(xb, yb), 0) * fx) * fy;
}

vec4 sample3d(sampler3D tex, vec3 size, float u, float v, float w)
{
  vec3 p = vec3(u, v, w) * size - 0.5;
  vec3 p0 = floor(p);
  vec3 f = p - p0;
  ivec3 a = clamp(ivec3(p0), ivec3(0), ivec3(size) - 1);
  ivec3 b = clamp(ivec3(p0) + 1, ivec3(0), ivec3(size) - 1);
  vec4 c00 = texelFetch(tex, ivec3(a.x, a.y, a.z), 0) * (1.0 - f.x) + texelFetch(tex, ivec3(b.x, a.y, a.z), 0) * f.x;
  vec4 c10 = texelFetch(tex, ivec3(a.x, b.y, a.z), 0) * (1.0 - f.x) + texelFetch(tex, ivec3(b.x, b.y, a.z), 0) * f.x;
  vec4 c01 = texelFetch(tex, ivec3(a.x, a.y, b.z), 0) * (1.0 - f.x) + texelFetch(tex, ivec3(b.x, a.y, b.z), 0) * f.x;
  vec4 c11 = texelFetch(tex, ivec3(a.x, b.y, b.z), 0) * (1.0 - f.x) + texelFetch(tex, ivec3(b.x, b.y, b.z), 0) * f.x;
  return (c00 * (1.0 - f.y) + c10 * f.y) * (1.0 - f.z) + (c01 * (1.0 - f.y) + c11 * f.y) * f.z;
}

/* ---- transmittance */
vec2 transmittance_uv(float r, float mu)
{
  float H = atm.radii.z;
  float rho = safe_sqrt(r * r - atm.radii.x * atm.radii.x);
  float d = distance_to_top(r, mu);
  float d_min = atm.radii.y - r, d_max = rho + H;
  return vec2(coord_from_unit((d - d_min) / (d_max - d_min), atm.sizes0.x), coord_from_unit(rho / H, atm.sizes0.y));
}

#ifdef USE_TRANSMITTANCE
vec4 T_top(float r, float mu)
{
  vec2 uv = transmittance_uv(r, mu);
  return sample2d(transmittance_tex, atm.sizes0.xy, uv.x, uv.y);
}
vec4 get_transmittance(float r, float mu, float d, bool ground)
{
  float r_d = clamp_radius(sqrt(d * d + 2.0 * r * mu * d + r * r));
  float mu_d = clamp_cosine((r * mu + d) / r_d);
  vec4 t;
  if (ground) {
    t = T_top(r_d, -mu_d) / max(T_top(r, -mu), vec4(1e-30));
  }
  else {
    t = T_top(r, mu) / max(T_top(r_d, mu_d), vec4(1e-30));
  }
  return min(t, vec4(1.0));
}
vec4 get_transmittance_to_sun(float r, float mu_s)
{
  float sin_h = atm.radii.x / r;
  float cos_h = -safe_sqrt(1.0 - sin_h * sin_h);
  float a = atm.phase.y * sin_h;
  float t = clamp((mu_s - cos_h + a) / (2.0 * a), 0.0, 1.0);
  return T_top(r, mu_s) * (t * t * (3.0 - 2.0 * t));
}
#endif

/* ---- scattering parameterisation */
/* x in [0, 1] of the mu_s dimension (bruneton.mu_s_unit): Bruneton's mapping, or with
 * atm.phase.z < atm.phase.w the twilight tables' (uniform in sun elevation from phase.z to
 * phase.w, radians, clamped) */
float mu_s_unit(float mu_s)
{
  if (atm.phase.z < atm.phase.w) {
    /* asin refined by two Newton steps on sin: llvmpipe's asin is ~1e-3 rad off, enough to
     * move the blend between columns whose twilight glow differs 70x by a few per cent */
    float m = clamp_cosine(mu_s), e = asin(m);
    e -= (sin(e) - m) / max(cos(e), 1e-3);
    e -= (sin(e) - m) / max(cos(e), 1e-3);
    return clamp((e - atm.phase.z) / (atm.phase.w - atm.phase.z), 0.0, 1.0);
  }
  float bottom = atm.radii.x, top = atm.radii.y, H = atm.radii.z;
  float d = distance_to_top(bottom, mu_s);
  float d_min = top - bottom, d_max = H;
  float a = (d - d_min) / (d_max - d_min);
  float A = (distance_to_top(bottom, atm.radii.w) - d_min) / (d_max - d_min);
  return max(1.0 - a / A, 0.0) / (1.0 + a);
}

/* mu_s_unit's inverse (bruneton.mu_s_from_unit) */
float mu_s_from_unit(float x_mu_s)
{
  if (atm.phase.z < atm.phase.w) {
    return sin(atm.phase.z + x_mu_s * (atm.phase.w - atm.phase.z));
  }
  float bottom = atm.radii.x, top = atm.radii.y, H = atm.radii.z;
  float d_min = top - bottom, d_max = H;
  float A = (distance_to_top(bottom, atm.radii.w) - d_min) / (d_max - d_min);
  float a = (A - x_mu_s * A) / (1.0 + x_mu_s * A);
  float d = d_min + min(a, A) * (d_max - d_min);
  return (d == 0.0) ? 1.0 : clamp_cosine((H * H - d * d) / (2.0 * bottom * d));
}

vec4 scattering_uvwz(float r, float mu, float mu_s, float nu, bool ground)
{
  float bottom = atm.radii.x, top = atm.radii.y, H = atm.radii.z;
  float rho = safe_sqrt(r * r - bottom * bottom);
  float u_r = coord_from_unit(rho / H, atm.sizes1.x);
  float r_mu = r * mu;
  float disc = r_mu * r_mu - r * r + bottom * bottom;
  float half_mu = atm.sizes1.y / 2.0;
  float u_mu;
  if (ground) {
    float d = -r_mu - safe_sqrt(disc);
    float d_min = r - bottom, d_max = rho;
    u_mu = 0.5 - 0.5 * coord_from_unit(d_max == d_min ? 0.0 : (d - d_min) / (d_max - d_min), half_mu);
  }
  else {
    float d = -r_mu + safe_sqrt(disc + H * H);
    float d_min = top - r, d_max = rho + H;
    u_mu = 0.5 + 0.5 * coord_from_unit((d - d_min) / (d_max - d_min), half_mu);
  }
  float u_mu_s = coord_from_unit(mu_s_unit(mu_s), atm.sizes1.z);
  return vec4((nu + 1.0) / 2.0, u_mu_s, u_mu, u_r);
}

/* (r, mu, mu_s, nu) of the texel at integer coordinates gid; ground flag out */
vec4 scattering_texel_params(ivec3 gid, out bool ground)
{
  float bottom = atm.radii.x, top = atm.radii.y, H = atm.radii.z;
  vec3 frag = vec3(gid) + 0.5;
  float frag_nu = floor(frag.x / atm.sizes1.z);
  float frag_mu_s = mod(frag.x, atm.sizes1.z);
  float u_nu = frag_nu / (atm.sizes1.w - 1.0);
  float u_mu_s = frag_mu_s / atm.sizes1.z;
  float u_mu = frag.y / atm.sizes1.y;
  float u_r = frag.z / atm.sizes1.x;
  float rho = H * unit_from_coord(u_r, atm.sizes1.x);
  float r = sqrt(rho * rho + bottom * bottom);
  float half_mu = atm.sizes1.y / 2.0;
  float mu;
  ground = u_mu < 0.5;
  if (ground) {
    float d_min = r - bottom, d_max = rho;
    float d = d_min + (d_max - d_min) * unit_from_coord(1.0 - 2.0 * u_mu, half_mu);
    mu = (d == 0.0) ? -1.0 : clamp_cosine(-(rho * rho + d * d) / (2.0 * r * d));
  }
  else {
    float d_min = top - r, d_max = rho + H;
    float d = d_min + (d_max - d_min) * unit_from_coord(2.0 * u_mu - 1.0, half_mu);
    mu = (d == 0.0) ? 1.0 : clamp_cosine((H * H - rho * rho - d * d) / (2.0 * r * d));
  }
  float mu_s = mu_s_from_unit(unit_from_coord(u_mu_s, atm.sizes1.z));
  float nu = clamp_cosine(u_nu * 2.0 - 1.0);
  float s = sqrt((1.0 - mu * mu) * (1.0 - mu_s * mu_s));
  nu = clamp(nu, mu * mu_s - s, mu * mu_s + s);
  return vec4(r, mu, mu_s, nu);
}

vec4 get_scattering(sampler3D tex, float r, float mu, float mu_s, float nu, bool ground)
{
  vec4 uvwz = scattering_uvwz(r, mu, mu_s, nu, ground);
  vec3 size = vec3(atm.sizes1.w * atm.sizes1.z, atm.sizes1.y, atm.sizes1.x);
  float tx = uvwz.x * (atm.sizes1.w - 1.0);
  float t0 = floor(tx);
  float f = tx - t0;
  vec4 a = sample3d(tex, size, (t0 + uvwz.y) / atm.sizes1.w, uvwz.z, uvwz.w);
  vec4 b = sample3d(tex, size, (t0 + 1.0 + uvwz.y) / atm.sizes1.w, uvwz.z, uvwz.w);
  return a * (1.0 - f) + b * f;
}

/* get_scattering, but geometric between the two mu_s texel columns around mu_s
 * (bruneton.get_scattering_log_mu_s; linear where either is 0): the transport's read of the
 * scattering density, which falls by orders of magnitude between columns near the horizon. */
vec4 get_scattering_log_mu_s(sampler3D tex, float r, float mu, float mu_s, float nu, bool ground)
{
  vec4 uvwz = scattering_uvwz(r, mu, mu_s, nu, ground);
  vec3 size = vec3(atm.sizes1.w * atm.sizes1.z, atm.sizes1.y, atm.sizes1.x);
  float n = atm.sizes1.z;
  float x = uvwz.y * n - 0.5;
  float j0 = clamp(floor(x), 0.0, n - 2.0);
  float f = clamp(x - j0, 0.0, 1.0);
  float tx = uvwz.x * (atm.sizes1.w - 1.0);
  float t0 = floor(tx);
  float g = tx - t0;
  vec4 s[2];
  for (int k = 0; k < 2; k++) {
    float uc = (j0 + float(k) + 0.5) / n;
    vec4 a = sample3d(tex, size, (t0 + uc) / atm.sizes1.w, uvwz.z, uvwz.w);
    vec4 b = sample3d(tex, size, (t0 + 1.0 + uc) / atm.sizes1.w, uvwz.z, uvwz.w);
    s[k] = a * (1.0 - g) + b * g;
  }
  vec4 res;
  for (int c = 0; c < 4; c++) {
    res[c] = (s[0][c] > 0.0 && s[1][c] > 0.0) ? exp((1.0 - f) * log(s[0][c]) + f * log(s[1][c]))
                                              : s[0][c] * (1.0 - f) + s[1][c] * f;
  }
  return res;
}

float rayleigh_phase(float nu) { return 3.0 / (16.0 * PI) * (1.0 + nu * nu); }
float mie_phase(float g, float nu)
{
  float k = 3.0 / (8.0 * PI) * (1.0 - g * g) / (2.0 + g * g);
  return k * (1.0 + nu * nu) / pow(1.0 + g * g - 2.0 * g * nu, 1.5);
}

/* ---- irradiance parameterisation */
vec2 irradiance_uv(float r, float mu_s)
{
  float x_r = (r - atm.radii.x) / (atm.radii.y - atm.radii.x);
  return vec2(coord_from_unit(mu_s * 0.5 + 0.5, atm.sizes0.z), coord_from_unit(x_r, atm.sizes0.w));
}
vec2 irradiance_texel_params(ivec2 gid)
{
  vec2 frag = vec2(gid) + 0.5;
  float x_mu_s = unit_from_coord(frag.x / atm.sizes0.z, atm.sizes0.z);
  float x_r = unit_from_coord(frag.y / atm.sizes0.w, atm.sizes0.w);
  return vec2(atm.radii.x + x_r * (atm.radii.y - atm.radii.x), clamp_cosine(2.0 * x_mu_s - 1.0));
}

#if defined(KERNEL_DENSITY) || defined(KERNEL_INDIRECT_IRRADIANCE)
vec4 scattering_of_order(float r, float mu, float mu_s, float nu, bool ground, int ord)
{
  if (ord == 1) {
    return get_scattering(single_rayleigh_tex, r, mu, mu_s, nu, ground) * rayleigh_phase(nu) +
           get_scattering(single_mie_tex, r, mu, mu_s, nu, ground) * mie_phase(atm.phase.x, nu);
  }
  return get_scattering(multiple_tex, r, mu, mu_s, nu, ground);
}
#endif

/* =========================================================================== kernels */

/* Whether a 3D invocation lies outside the scattering texture (nu x mu_s, mu, r). */
bool outside_scattering(ivec3 gid)
{
  return gid.x >= int(atm.sizes1.w * atm.sizes1.z) || gid.y >= int(atm.sizes1.y) || gid.z >= int(atm.sizes1.x);
}

/* The view ray a scattering texel stands for, and its length to the ground or the top. */
void scattering_ray(ivec3 gid, out float r, out float mu, out float mu_s, out float nu, out bool ground,
                    out float dmax)
{
  vec4 p = scattering_texel_params(gid, ground);
  r = p.x;
  mu = p.y;
  mu_s = p.z;
  nu = p.w;
  dmax = distance_to_nearest(r, mu, ground);
}

#ifdef KERNEL_TRANSMITTANCE
void main()
{
  ivec2 gid = ivec2(gl_GlobalInvocationID.xy);
  if (gid.x >= int(atm.sizes0.x) || gid.y >= int(atm.sizes0.y)) {
    return;
  }
  float H = atm.radii.z;
  float x_mu = unit_from_coord((float(gid.x) + 0.5) / atm.sizes0.x, atm.sizes0.x);
  float x_r = unit_from_coord((float(gid.y) + 0.5) / atm.sizes0.y, atm.sizes0.y);
  float rho = H * x_r;
  float r = sqrt(rho * rho + atm.radii.x * atm.radii.x);
  float d_min = atm.radii.y - r, d_max = rho + H;
  float dd = d_min + x_mu * (d_max - d_min);
  float mu = (dd == 0.0) ? 1.0 : clamp_cosine((H * H - rho * rho - dd * dd) / (2.0 * r * dd));
  float d_top = distance_to_top(r, mu);
  int n = ray_node_count(int(atm.samples.x));
  vec4 f_prev = vec4(0.0), L = vec4(0.0);
  float d_prev = 0.0;
  for (int i = 0; i <= n; i++) {
    float d = ray_node(r, mu, d_top, int(atm.samples.x), i);
    float ri = sqrt(d * d + 2.0 * r * mu * d + r * r) - atm.radii.x;
    vec4 f = vec4(profile_density(0, ri), profile_density(1, ri), profile_density(2, ri), 0.0);
    if (i > 0) {
      L += exp_segment(f_prev, f, d - d_prev);
    }
    f_prev = f;
    d_prev = d;
  }
  vec4 tau = atm.rayleigh * L.x + atm.mie_extinction * L.y + atm.ozone * L.z;
  imageStore(out_image, gid, exp(-tau));
}
#endif

#ifdef KERNEL_DIRECT_IRRADIANCE
void main()
{
  ivec2 gid = ivec2(gl_GlobalInvocationID.xy);
  if (gid.x >= int(atm.sizes0.z) || gid.y >= int(atm.sizes0.w)) {
    return;
  }
  vec2 rm = irradiance_texel_params(gid);
  float a = atm.phase.y, mu_s = rm.y;
  float c = mu_s < -a ? 0.0 : (mu_s > a ? mu_s : (mu_s + a) * (mu_s + a) / (4.0 * a));
  imageStore(out_image, gid, atm.solar * T_top(rm.x, mu_s) * c);
}
#endif

#ifdef KERNEL_SINGLE
void main()
{
  ivec3 gid = ivec3(gl_GlobalInvocationID.xyz);
  if (outside_scattering(gid)) {
    return;
  }
  bool ground;
  float r, mu, mu_s, nu, dmax;
  scattering_ray(gid, r, mu, mu_s, nu, ground, dmax);
  int ns = int(atm.samples.y);
  int n = ray_node_count(ns);
  vec4 sr = vec4(0.0), sm = vec4(0.0), fr_prev = vec4(0.0), fm_prev = vec4(0.0);
  float d_prev = 0.0;
  for (int i = 0; i <= n; i++) {
    float d = ray_node(r, mu, dmax, ns, i);
    float r_d = clamp_radius(sqrt(d * d + 2.0 * r * mu * d + r * r));
    float mu_s_d = clamp_cosine((r * mu_s + d * nu) / r_d);
    vec4 t = get_transmittance(r, mu, d, ground) * get_transmittance_to_sun(r_d, mu_s_d);
    vec4 fr = t * profile_density(0, r_d - atm.radii.x);
    vec4 fm = t * profile_density(1, r_d - atm.radii.x);
    if (i > 0) {
      sr += exp_segment(fr_prev, fr, d - d_prev);
      sm += exp_segment(fm_prev, fm, d - d_prev);
    }
    fr_prev = fr;
    fm_prev = fm;
    d_prev = d;
  }
  imageStore(out_image, gid, sr * atm.solar * atm.rayleigh);
  imageStore(out_image2, gid, sm * atm.solar * atm.mie_scattering);
}
#endif

#ifdef KERNEL_DENSITY
void main()
{
  ivec3 gid = ivec3(gl_GlobalInvocationID.xyz);
  if (outside_scattering(gid)) {
    return;
  }
  bool ground_unused;
  vec4 p = scattering_texel_params(gid, ground_unused);
  float r = p.x, mu = p.y, mu_s = p.z, nu = p.w;
  int ns = int(atm.samples.z);
  float dphi = PI / float(ns);
  float wx0 = safe_sqrt(1.0 - mu * mu);
  float sx = (wx0 == 0.0) ? 0.0 : (nu - mu * mu_s) / wx0;
  float sy = safe_sqrt(1.0 - sx * sx - mu_s * mu_s);
  float h = r - atm.radii.x;
  vec4 beta_r = profile_density(0, h) * atm.rayleigh;
  vec4 beta_m = profile_density(1, h) * atm.mie_scattering;
  vec4 acc = vec4(0.0);
  /* zenith: Gauss-Legendre in mu on three pieces, below the horizon, a band of width
     HORIZON_BAND above it and the rest of the sky (sphere_zenith_nodes) */
  int hn = max(ns / 2, 1);
  float mu_h = -safe_sqrt(1.0 - (atm.radii.x / r) * (atm.radii.x / r));
  float mu_b = mu_h + HORIZON_BAND;
  for (int l = 0; l < 3 * hn; l++) {
    int piece = l / hn;
    float lo = (piece == 0) ? -1.0 : ((piece == 1) ? mu_h : mu_b);
    float hi = (piece == 0) ? mu_h : ((piece == 1) ? mu_b : 1.0);
    float half_w = 0.5 * (hi - lo);
    vec4 q = atm.quad[l % hn];
    float ct = lo + half_w * (q.x + 1.0), wmu = half_w * q.y;
    float st = safe_sqrt(1.0 - ct * ct);
    bool ground = ray_intersects_ground(r, ct);
    float d_g = ground ? distance_to_bottom(r, ct) : 0.0;
    vec4 T_g = ground ? get_transmittance(r, ct, d_g, true) : vec4(0.0);
    for (int m = 0; m < 2 * ns; m++) {
      float phi = (float(m) + 0.5) * dphi;
      float wix = cos(phi) * st, wiy = sin(phi) * st, wiz = ct;
      float d_omega = wmu * dphi;
      float nu1 = sx * wix + sy * wiy + mu_s * wiz;
      vec4 L = scattering_of_order(r, wiz, mu_s, nu1, ground, order - 1);
      if (ground) {
        vec3 g = vec3(d_g * wix, d_g * wiy, r + d_g * wiz);
        float gn = length(g);
        float mu_g = clamp_cosine(dot(g, vec3(sx, sy, mu_s)) / (gn > 0.0 ? gn : 1.0));
        vec2 uv = irradiance_uv(atm.radii.x, mu_g);
        vec4 E = sample2d(irradiance_tex, atm.sizes0.zw, uv.x, uv.y);
        L += T_g * atm.albedo * (1.0 / PI) * E;
      }
      float nu2 = wx0 * wix + mu * wiz;
      acc += L * (beta_r * rayleigh_phase(nu2) + beta_m * mie_phase(atm.phase.x, nu2)) * d_omega;
    }
  }
  imageStore(out_image, gid, acc);
}
#endif

#ifdef KERNEL_INDIRECT_IRRADIANCE
void main()
{
  ivec2 gid = ivec2(gl_GlobalInvocationID.xy);
  if (gid.x >= int(atm.sizes0.z) || gid.y >= int(atm.sizes0.w)) {
    return;
  }
  vec2 rm = irradiance_texel_params(gid);
  float r = rm.x, mu_s = rm.y;
  int n = int(atm.samples.w);
  float dphi = PI / float(n), dtheta = PI / float(n);
  float sx = safe_sqrt(1.0 - mu_s * mu_s);
  vec4 acc = vec4(0.0);
  for (int j = 0; j < n / 2; j++) {
    float theta = (float(j) + 0.5) * dtheta;
    float ct = cos(theta), st = sin(theta);
    for (int i = 0; i < 2 * n; i++) {
      float phi = (float(i) + 0.5) * dphi;
      float wx = cos(phi) * st, wz = ct;
      float nu = wx * sx + wz * mu_s;
      acc += scattering_of_order(r, wz, mu_s, nu, false, order) * (wz * st * dtheta * dphi);
    }
  }
  imageStore(out_image, gid, acc);
}
#endif

#ifdef KERNEL_MULTIPLE
void main()
{
  ivec3 gid = ivec3(gl_GlobalInvocationID.xyz);
  if (outside_scattering(gid)) {
    return;
  }
  bool ground;
  float r, mu, mu_s, nu, dmax;
  scattering_ray(gid, r, mu, mu_s, nu, ground, dmax);
  int ns = int(atm.samples.y);
  int n = ray_node_count(ns);
  vec4 acc = vec4(0.0), f_prev = vec4(0.0);
  float d_prev = 0.0;
  for (int i = 0; i <= n; i++) {
    float d = ray_node(r, mu, dmax, ns, i);
    float r_i = clamp_radius(sqrt(d * d + 2.0 * r * mu * d + r * r));
    float mu_i = clamp_cosine((r * mu + d) / r_i);
    float mu_s_i = clamp_cosine((r * mu_s + d * nu) / r_i);
#ifdef LOG_MU_S
    vec4 J = get_scattering_log_mu_s(density_tex, r_i, mu_i, mu_s_i, nu, ground);
#else
    vec4 J = get_scattering(density_tex, r_i, mu_i, mu_s_i, nu, ground);
#endif
    vec4 f = J * get_transmittance(r, mu, d, ground);
    if (i > 0) {
      acc += exp_segment(f_prev, f, d - d_prev);
    }
    f_prev = f;
    d_prev = d;
  }
  imageStore(out_image, gid, acc);
}
#endif

/* ---- the per-sun sky's grid (core/sky/sun_sky.py sky_grid), for the texture of one sun:
 * one invocation per grid point (azimuth j from the sun, row i of zenith cosines), viewer
 * at radius viewer_r, sun at cosine sun_mu_s. Writes single scattering without the phases
 * (S_R, S_M: sun_sky.single_scattering, exponential segments for the optical depth along
 * the ray and for the integral) and, for rays to the sky, orders 2..N from the
 * multiple-only table (sun_sky.multiple_log_mu_s: the two mu_s texel columns around the
 * sun at the same view zenith and azimuth, phase p_R, blended geometrically). Rays to the
 * ground get 0 in out_image3 (the numpy core adds the ground and aerial perspective). */
#ifdef KERNEL_SUN_GRID
/* mu_s at the centre of mu_s texel column j (sun_sky.texel_mu_s) */
float texel_mu_s(int j)
{
  return clamp(mu_s_from_unit(float(j) / (atm.sizes1.z - 1.0)), -1.0, 1.0);
}

float nu_at(float mu, float mu_s, float cos_phi)
{
  return clamp_cosine(mu * mu_s + cos_phi * safe_sqrt(1.0 - mu * mu) * safe_sqrt(1.0 - mu_s * mu_s));
}

void main()
{
  ivec2 gid = ivec2(gl_GlobalInvocationID.xy);
  if (gid.x >= n_phi || gid.y >= n_rows) {
    return;
  }
  float r = viewer_r, mu_s = sun_mu_s;
  float mu = texelFetch(rows_tex, ivec2(gid.y, 0), 0).x;
  float cos_phi = cos(PI * float(gid.x) / float(n_phi - 1));
  float nu = nu_at(mu, mu_s, cos_phi);
  /* The ground test and distance in a form float32 keeps for a viewer on the ground:
   * r_b^2 - r^2 (1 - mu^2) = (r_b mu^2 / (1 + s) - h s)(r_b + r s), s = sqrt(1 - mu^2),
   * and d_bot = h (r + r_b) / (-r mu + sqrt(disc)) (the conjugate of eq. (3)'s root);
   * the textbook forms cancel to ~15 m at r = r_b, a spurious sliver of sky below it. */
  float st = safe_sqrt(1.0 - mu * mu), h0 = r - atm.radii.x;
  float disc = (atm.radii.x * mu * mu / (1.0 + st) - h0 * st) * (atm.radii.x + r * st);
  bool ground = mu < 0.0 && disc >= 0.0;
  float dmax = ground ? h0 * (r + atm.radii.x) / max(-r * mu + sqrt(disc), 1e-30) : distance_to_top(r, mu);
  int n = ray_node_count(steps);
  vec4 tau = vec4(0.0), sr = vec4(0.0), sm = vec4(0.0), sig_prev = vec4(0.0), fr_prev = vec4(0.0),
       fm_prev = vec4(0.0);
  float d_prev = 0.0;
  for (int i = 0; i <= n; i++) {
    float d = ray_node(r, mu, dmax, steps, i);
    float r_d = clamp_radius(sqrt(d * d + 2.0 * r * mu * d + r * r));
    float mu_s_d = clamp_cosine((r * mu_s + d * nu) / r_d);
    float h = r_d - atm.radii.x;
    float rho_r = profile_density(0, h), rho_m = profile_density(1, h), rho_o = profile_density(2, h);
    vec4 sig = atm.rayleigh * rho_r + atm.mie_extinction * rho_m + atm.ozone * rho_o;
    if (i > 0) {
      tau += exp_segment(sig_prev, sig, d - d_prev);
    }
    vec4 ts = exp(-tau) * get_transmittance_to_sun(r_d, mu_s_d);
    vec4 fr = ts * rho_r, fm = ts * rho_m;
    if (i > 0) {
      sr += exp_segment(fr_prev, fr, d - d_prev);
      sm += exp_segment(fm_prev, fm, d - d_prev);
    }
    sig_prev = sig;
    fr_prev = fr;
    fm_prev = fm;
    d_prev = d;
  }
  imageStore(out_image, gid, sr * atm.solar * atm.rayleigh);
  imageStore(out_image2, gid, sm * atm.solar * atm.mie_scattering);
  vec4 m = vec4(0.0);
  if (!ground) {
    float x = clamp(scattering_uvwz(r, mu, mu_s, nu, false).y * atm.sizes1.z - 0.5, 0.0, atm.sizes1.z - 1.0);
    int j0 = min(int(floor(x)), int(atm.sizes1.z) - 2);
    float f = x - float(j0);
    if (mu_s < texel_mu_s(1)) {
      /* deep twilight: geometric extrapolation in the sun's zenith angle from columns 1, 2
       * (sun_sky.multiple_log_mu_s) */
      float th1 = acos(texel_mu_s(1)), th2 = acos(texel_mu_s(2));
      j0 = 1;
      f = (acos(max(mu_s, texel_mu_s(0))) - th1) / (th2 - th1);
    } else if (texel_mu_s(j0 + 1) <= 0.0) {
      /* twilight between two columns below the horizon: the fraction in the sun's zenith angle */
      float ta = acos(texel_mu_s(j0)), tb = acos(texel_mu_s(j0 + 1));
      f = (acos(mu_s) - ta) / (tb - ta);
    }
    float ms0 = texel_mu_s(j0), ms1 = texel_mu_s(j0 + 1);
    float nu0 = nu_at(mu, ms0, cos_phi), nu1 = nu_at(mu, ms1, cos_phi);
    vec4 m0 = get_scattering(multiple_tex, r, mu, ms0, nu0, false) * rayleigh_phase(nu0);
    vec4 m1 = get_scattering(multiple_tex, r, mu, ms1, nu1, false) * rayleigh_phase(nu1);
    for (int k = 0; k < 4; k++) {
      m[k] = (m0[k] > 0.0 && m1[k] > 0.0) ? exp((1.0 - f) * log(m0[k]) + f * log(m1[k]))
                                          : max(m0[k] * (1.0 - f) + m1[k] * f, 0.0);
    }
  }
  imageStore(out_image3, gid, m);
}
#endif
