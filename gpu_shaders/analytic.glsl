/* analytic: Sun et al. 2005 airlight, core/methods/analytic.py line for line (float32).
 * Needs common/scene.glsl, common/march.glsl, the sampler airlight_table (N x N RGBA:
 * F, dF/dv, v node, u node; core/numerics/airlight_table.py) and the defines AIRLIGHT_N,
 * AIRLIGHT_U_MAX, and GL_X / GL_W (32-point Gauss-Legendre) prepended by analytic.py;
 * the sampler g0_table (G0_NT x G0_NTHETA, R: ln(G0 e^T); core/numerics/surface_table.py)
 * with the defines G0_NT, G0_NTHETA, G0_T_MAX;
 * the sampler gn_table (G_n tables stacked, GN_NT rows each x GN_NTHETA, R: ln(G_n e^T);
 * core/numerics/specular_table.py) with the defines GN_NT, GN_NTHETA, GN_T_MAX, and
 * surface_material (1 x triangles, RGBA: k_s, n_exp, table index, 0);
 * push constants quad_nodes = 32, surface_scattering (0 or 1). */
#define HALF_PI 1.5707963267948966

/* core/numerics/airlight_table.py _hermite: cubic Hermite in v with the exact derivatives. */
float hermite_v(vec4 a, vec4 b, float v)
{
  float h = b.z - a.z;
  float x = clamp((v - a.z) / h, 0.0, 1.0);
  float x2 = x * x;
  float x3 = x2 * x;
  return (2.0 * x3 - 3.0 * x2 + 1.0) * a.x + (x3 - 2.0 * x2 + x) * h * a.y +
         (3.0 * x2 - 2.0 * x3) * b.x + (x3 - x2) * h * b.y;
}

/* core/numerics/airlight_table.py lookup: F(u, v), linear in s = sqrt(u / U_MAX), Hermite in v. */
float airlight_F(float u, float v)
{
  u = clamp(u, 0.0, AIRLIGHT_U_MAX);
  v = clamp(v, 0.0, HALF_PI);
  float s = sqrt(u / AIRLIGHT_U_MAX);
  float t = 1.0 - sqrt(max(1.0 - v / HALF_PI, 0.0));
  float x = s * float(AIRLIGHT_N - 1);
  float y = t * float(AIRLIGHT_N - 1);
  int i0 = clamp(int(floor(x)), 0, AIRLIGHT_N - 2);
  int j0 = clamp(int(floor(y)), 0, AIRLIGHT_N - 2);
  float fx = x - float(i0);
  float c0 = hermite_v(texelFetch(airlight_table, ivec2(i0, j0), 0),
                       texelFetch(airlight_table, ivec2(i0, j0 + 1), 0), v);
  float c1 = hermite_v(texelFetch(airlight_table, ivec2(i0 + 1, j0), 0),
                       texelFetch(airlight_table, ivec2(i0 + 1, j0 + 1), 0), v);
  return c0 * (1.0 - fx) + c1 * fx;
}

/* core/numerics/airlight_table.py bracket_quadrature: exp(-tc) [F(u, v1) - F(u, gamma/2)] as one
 * integral over w = ln psi, 32-point Gauss-Legendre, no cancellation. The node count comes
 * from a push constant (always 32): a loop of constant length is unrolled, and llvmpipe then
 * runs it even where no pixel takes this branch (2.6x slower images). */
float bracket_quadrature(float tc, float u, float psi0, float psi1)
{
  psi1 = min(psi1, psi0);
  float w0 = log(max(psi1, 1e-30));
  float w1 = log(max(psi0, 1e-30));
  float half_len = 0.5 * (w1 - w0);
  float mid = 0.5 * (w1 + w0);
  float total = 0.0;
  for (int k = 0; k < quad_nodes; k++) {
    float w = mid + half_len * GL_X[k];
    total += GL_W[k] * exp(w - (tc + u / tan(exp(w))));
  }
  return total * half_len;
}

/* core/numerics/surface_table.py lookup: G0(T, theta_s), bilinear in (sqrt(T / T_MAX), theta_s)
 * on ln(G0 e^T), the shape held at T_MAX beyond it. */
float surface_g0(float t_sp, float theta_s)
{
  float tc = clamp(t_sp, 0.0, G0_T_MAX);
  float th = clamp(theta_s, 0.0, PI);
  float x = sqrt(tc / G0_T_MAX) * float(G0_NT - 1);
  float y = th * (float(G0_NTHETA - 1) / PI);
  int i = clamp(int(floor(x)), 0, G0_NT - 2);
  int j = clamp(int(floor(y)), 0, G0_NTHETA - 2);
  float fx = x - float(i);
  float fy = y - float(j);
  float low = texelFetch(g0_table, ivec2(j, i), 0).r * (1.0 - fx) + texelFetch(g0_table, ivec2(j, i + 1), 0).r * fx;
  float high = texelFetch(g0_table, ivec2(j + 1, i), 0).r * (1.0 - fx) +
               texelFetch(g0_table, ivec2(j + 1, i + 1), 0).r * fx;
  return exp(low * (1.0 - fy) + high * fy - t_sp);
}

/* core/numerics/specular_table.py lookup: G_n(T, theta_r) from table ``idx``, bilinear in
 * (sqrt(T / T_MAX), sqrt(theta_r / pi)) on ln(G_n e^T), the shape held at T_MAX beyond it. */
float surface_gn(float t_sp, float theta_r, int idx)
{
  float tc = clamp(t_sp, 0.0, GN_T_MAX);
  float th = clamp(theta_r, 0.0, PI);
  float x = sqrt(tc / GN_T_MAX) * float(GN_NT - 1);
  float y = sqrt(th / PI) * float(GN_NTHETA - 1);
  int i = clamp(int(floor(x)), 0, GN_NT - 2);
  int j = clamp(int(floor(y)), 0, GN_NTHETA - 2);
  float fx = x - float(i);
  float fy = y - float(j);
  int row = idx * GN_NT + i;
  float low = texelFetch(gn_table, ivec2(j, row), 0).r * (1.0 - fx) + texelFetch(gn_table, ivec2(j, row + 1), 0).r * fx;
  float high = texelFetch(gn_table, ivec2(j + 1, row), 0).r * (1.0 - fx) +
               texelFetch(gn_table, ivec2(j + 1, row + 1), 0).r * fx;
  return exp(low * (1.0 - fy) + high * fy - t_sp);
}

/* core/methods/analytic.py specular_radiance: the Phong lobe's radiance per unit k_s. */
vec3 specular_radiance(int l, vec3 p, vec3 normal, vec3 d, vec3 sigma_s, vec3 sigma_t, float r_in, float n_exp,
                       int idx)
{
  vec3 to_light;
  float dist;
  vec3 E = light_incident(l, p, to_light, dist);
  vec3 refl = d - 2.0 * dot(d, normal) * normal;
  float cos_r = clamp(dot(refl, to_light), -1.0, 1.0);
  vec3 t_sp = sigma_t * r_in;
  float lobe = dot(normal, to_light) > 0.0 ? pow(max(cos_r, 0.0), n_exp) : 0.0;
  vec3 out_l = E * exp(-t_sp) * lobe;
  /* G0 and G_n are the isotropic light's: a spot reflects only directly (analytic.py) */
  if (surface_scattering != 0 && int(scene.lights[l].kind.x) != LIGHT_SPOT) {
    float theta = acos(cos_r);
    vec3 gn = vec3(surface_gn(t_sp.r, theta, idx), surface_gn(t_sp.g, theta, idx), surface_gn(t_sp.b, theta, idx));
    out_l += sigma_s * scene.lights[l].radiance.rgb / (2.0 * PI * max(dist, 1e-6)) * gn;
  }
  return (n_exp + 2.0) / (2.0 * PI) * out_l;
}

/* core/methods/analytic.py surface_irradiance: direct and (surface_scattering) single-scattered. */
vec3 surface_irradiance(int l, vec3 p, vec3 normal, vec3 sigma_s, vec3 sigma_t, float r_in)
{
  vec3 to_light;
  float dist;
  vec3 E = light_incident(l, p, to_light, dist);
  float c = dot(normal, to_light);
  vec3 t_sp = sigma_t * r_in;
  vec3 out_e = E * exp(-t_sp) * max(c, 0.0);
  /* G0 and G_n are the isotropic light's: a spot reflects only directly (analytic.py) */
  if (surface_scattering != 0 && int(scene.lights[l].kind.x) != LIGHT_SPOT) {
    float theta = acos(clamp(c, -1.0, 1.0));
    vec3 g0 = vec3(surface_g0(t_sp.r, theta), surface_g0(t_sp.g, theta), surface_g0(t_sp.b, theta));
    out_e += sigma_s * scene.lights[l].radiance.rgb / (2.0 * PI * max(dist, 1e-6)) * g0;
  }
  return out_e;
}

/* core/methods/analytic.py uses_table: the pixel rule shared with numpy. */
bool uses_table(float cos_gamma, float u)
{
  return cos_gamma >= 0.0 && u <= AIRLIGHT_U_MAX;
}

/* core/methods/analytic.py cone_span: the part [a, b] of w + s d, s in [s0, s1] (w from the apex),
 * inside the convex cone (axis, cos_m); b <= a on a miss. */
vec2 cone_span(vec3 w, vec3 d, float s0, float s1, vec3 axis, float cos_m)
{
  float c2 = cos_m * cos_m;
  float da = dot(d, axis);
  float wa = dot(w, axis);
  float A = da * da - c2;
  float B = 2.0 * (wa * da - c2 * dot(w, d));
  float C = wa * wa - c2 * dot(w, w);
  float root = sqrt(max(B * B - 4.0 * A * C, 0.0));
  float r1, r2;
  if (abs(A) < 1e-12) {
    r1 = B != 0.0 ? -C / B : s0;
    r2 = r1;
  }
  else {
    r1 = (-B - root) / (2.0 * A);
    r2 = (-B + root) / (2.0 * A);
  }
  r1 = clamp(r1, s0, s1);
  r2 = clamp(r2, s0, s1);
  float e[4] = float[4](s0, min(r1, r2), max(r1, r2), s1);
  float a = INF;
  float b = -INF;
  for (int k = 0; k < 3; k++) {
    vec3 x = w + 0.5 * (e[k] + e[k + 1]) * d;
    if (e[k + 1] > e[k] && dot(x, axis) >= cos_m * length(x)) {
      a = min(a, e[k]);
      b = max(b, e[k + 1]);
    }
  }
  return b > a ? vec2(a, b) : vec2(s0);
}

/* core/methods/analytic.py mask_cosine: the hard cone where the spot's falloff is 1/2. */
float mask_cosine(int l)
{
  return scene.lights[l].kind.y + 0.5 * scene.lights[l].kind.z;
}

/* core/methods/analytic.py airlight, one light, RGB; a spot's cone (spot != 0) masks the ray. */
vec3 airlight(vec3 v, vec3 d, float d_vp, vec3 light_pos, vec3 intensity, vec3 sigma_s, vec3 sigma_t, int spot,
              vec3 axis, float cos_m)
{
  if (!(d_vp > 0.0)) {
    return vec3(0.0);
  }
  vec3 w = light_pos - v;
  float dist = max(length(w), 1e-6);
  float cos_g = dot(w, d) / dist;
  float sin_g = max(length(cross(d, w)) / dist, 1e-7);
  float h = dist * sin_g;
  float gamma = atan(sin_g, cos_g);
  float s0 = -dist * cos_g;
  vec2 span = vec2(s0, d_vp - dist * cos_g);
  if (spot != 0) {
    span = cone_span(d * (dist * cos_g) - w, d, span.x, span.y, axis, cos_m);
    if (!(span.y > span.x)) {
      return vec3(0.0);
    }
  }
  bool start = span.x > s0;
  float q = span.y / h;
  float v1 = 0.25 * PI + 0.5 * atan(q);
  float q_a = span.x / h;
  float v0 = start ? 0.25 * PI + 0.5 * atan(q_a) : 0.5 * gamma;
  float psi0 = start ? 0.5 * atan(1.0, q_a) : 0.5 * atan(sin_g, -cos_g);
  float psi1 = 0.5 * atan(1.0, q);
  vec3 result;
  for (int c = 0; c < 3; c++) {
    float u = sigma_t[c] * h;
    float tc = sigma_t[c] * dist * cos_g;
    float bracket;
    if (uses_table(cos_g, u)) {
      bracket = exp(-tc) * max(airlight_F(u, v1) - airlight_F(u, v0), 0.0);
    }
    else {
      bracket = bracket_quadrature(tc, u, psi0, psi1);
    }
    result[c] = sigma_s[c] * intensity[c] / (2.0 * PI * h) * bracket;
  }
  return result;
}

void main()
{
  ivec2 gid = ivec2(gl_GlobalInvocationID.xy);
  if (gid.x >= int(scene.resolution.x) || gid.y >= int(scene.resolution.y)) {
    return;
  }
  ivec2 pix = pixel_from_top(gid);
  vec3 o, d;
  camera_ray(vec2(pix) + 0.5, o, d);
  vec3 normal, albedo;
  int tri;
  float t_hit = opaque_surface_k(o, d, normal, albedo, tri);
  vec2 t = medium_interval(o, d, t_hit);
  float d_vp = max(t.y - t.x, 0.0);
  vec3 v = o + max(t.x, 0.0) * d;
  MediumData m = scene.media[0];
  vec3 sigma_s = m.kind.z * m.sigma_s.rgb;
  vec3 sigma_t = m.kind.z * (m.sigma_s.rgb + m.sigma_a.rgb);
  int n_lights = int(scene.counts.y);
  vec3 L = vec3(0.0);
  for (int l = 0; l < n_lights; l++) {
    LightData ld = scene.lights[l];
    int spot = int(ld.kind.x) == LIGHT_SPOT ? 1 : 0;
    L += airlight(v, d, d_vp, ld.position.xyz, ld.radiance.rgb, sigma_s, sigma_t, spot, ld.direction.xyz, mask_cosine(l));
  }
  vec3 T = exp(-sigma_t * d_vp);
  vec3 behind = scene.background.rgb;
  if (t_hit < INF) {
    vec3 p = o + t_hit * d;
    behind = vec3(0.0);
    vec4 material = texelFetch(surface_material, ivec2(tri, 0), 0);
    for (int l = 0; l < n_lights; l++) {
      vec3 to_light;
      float dist;
      light_incident(l, p, to_light, dist);
      vec2 tl = intersect_box(p, to_light, scene.bounds_lo.xyz, scene.bounds_hi.xyz);
      float inside = max(min(tl.y, dist) - max(tl.x, 0.0), 0.0);
      behind += albedo / PI * surface_irradiance(l, p, normal, sigma_s, sigma_t, inside);
      if (material.x > 0.0) {
        behind += material.x * specular_radiance(l, p, normal, d, sigma_s, sigma_t, inside, material.y,
                                                 int(material.z + 0.5));
      }
    }
  }
  imageStore(result, gid, vec4(L + T * behind, 1.0 - (T.r + T.g + T.b) / 3.0));
}
