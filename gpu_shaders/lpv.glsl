// One LPV propagation iteration over every cascade at once (core/numerics/lpv_propagation.py
// propagate_once, float32): each cell gathers from its 6 neighbours through the 5 faces not
// shared with the source. The K cascades of n^3 cells are stacked along z (cascade k holds
// z in [k n, (k + 1) n)); src_r/g/b: the previous iteration's intensity SH per colour
// channel (RGBA = Y00, Y1x, Y1y, Y1z); occlusion: per direction d (0..5: +x, -x, +y, -y,
// +z, -z) the blocking SH at the face each cell shares with its source (lpv_propagation
// face_occlusion), direction d's block at x in [d n, (d + 1) n); keep_*: the in-medium
// step's per-cell factors. The result goes to dst_* and is added to acc (the three
// channels side by side along x: channel c at x in [c n, (c + 1) n)).
//
// The stencil is written out per direction (gather() inlined with constant arguments): the
// five face directions are d and normalize(d +- e_b / 2), so I_s(w_f) = p + q +- r_b with
// p = Y00 s0, q = Y1 s_a sgn / sqrt(1.25) (Y1 s_a sgn on the opposite face) and
// r_b = Y1 s_b / (2 sqrt(1.25)); each face's emission lobe dW/pi (C0, C1 n_f) has two
// non-zero coefficients.

#if !defined(LPV_GATHER) && !defined(LPV_CAMERA_SIDE)
const float Y00 = 0.28209479177387814;
const float Y1 = 0.4886025119029199;
const float RS = 0.8944271909999159;  // 1 / sqrt(1.25)
const float PI = 3.141592653589793;
const float EO0 = 0.4006696846462392 / PI * 0.886226925452758;
const float EO1 = 0.4006696846462392 / PI * 1.0233267079464885;
const float ES0 = 0.4234313544367734 / PI * 0.886226925452758;
const float ES1 = 0.4234313544367734 / PI * 1.0233267079464885;

// the five occlusion factors 1 - clamp(B(w_f), 0, 1): opposite, +b1, -b1, +b2, -b2
struct Faces {
  float o, p1, m1, p2, m2;
};

Faces face_values(vec4 s, int a, int b1, int b2, float sgn)
{
  float p = Y00 * s.x;
  float qo = Y1 * sgn * s[1 + a];
  float q = RS * qo;
  float r1 = 0.5 * RS * Y1 * s[1 + b1];
  float r2 = 0.5 * RS * Y1 * s[1 + b2];
  return Faces(p + qo, p + q + r1, p + q - r1, p + q + r2, p + q - r2);
}

vec4 emit(vec4 s, Faces w, int a, int b1, int b2, float sgn)
{
  Faces i = face_values(s, a, b1, b2, sgn);
  if (clamp_negative == 1) {
    i = Faces(max(i.o, 0.0), max(i.p1, 0.0), max(i.m1, 0.0), max(i.p2, 0.0), max(i.m2, 0.0));
  }
  i = Faces(i.o * w.o, i.p1 * w.p1, i.m1 * w.m1, i.p2 * w.p2, i.m2 * w.m2);
  vec4 out_ = vec4(EO0 * i.o + ES0 * (i.p1 + i.m1 + i.p2 + i.m2), 0.0, 0.0, 0.0);
  out_[1 + a] += sgn * EO1 * i.o;
  out_[1 + b1] += ES1 * (i.p1 - i.m1);
  out_[1 + b2] += ES1 * (i.p2 - i.m2);
  return out_;
}

void gather(ivec3 c, int z0, int dir, int a, int b1, int b2, float sgn,
            inout vec4 out_r, inout vec4 out_g, inout vec4 out_b)
{
  ivec3 s = c;
  s[a] -= int(sgn);
  int lo = (a == 2) ? z0 : 0;
  if (s[a] < lo || s[a] >= lo + n) {
    return;
  }
  Faces w = Faces(1.0, 1.0, 1.0, 1.0, 1.0);
  if (use_geometry == 1) {
    Faces b = face_values(imageLoad(occlusion, ivec3(c.x + dir * n, c.y, c.z)), a, b1, b2, sgn);
    w = Faces(1.0 - clamp(b.o, 0.0, 1.0), 1.0 - clamp(b.p1, 0.0, 1.0), 1.0 - clamp(b.m1, 0.0, 1.0),
              1.0 - clamp(b.p2, 0.0, 1.0), 1.0 - clamp(b.m2, 0.0, 1.0));
  }
  out_r += emit(imageLoad(src_r, s), w, a, b1, b2, sgn);
  out_g += emit(imageLoad(src_g, s), w, a, b1, b2, sgn);
  out_b += emit(imageLoad(src_b, s), w, a, b1, b2, sgn);
}

void main()
{
  ivec3 c = ivec3(gl_GlobalInvocationID);
  if (c.x >= n || c.y >= n || c.z >= n * cascades) {
    return;
  }
  int z0 = (c.z / n) * n;
  vec4 out_r = vec4(0.0), out_g = vec4(0.0), out_b = vec4(0.0);
  gather(c, z0, 0, 0, 1, 2, 1.0, out_r, out_g, out_b);
  gather(c, z0, 1, 0, 1, 2, -1.0, out_r, out_g, out_b);
  gather(c, z0, 2, 1, 2, 0, 1.0, out_r, out_g, out_b);
  gather(c, z0, 3, 1, 2, 0, -1.0, out_r, out_g, out_b);
  gather(c, z0, 4, 2, 0, 1, 1.0, out_r, out_g, out_b);
  gather(c, z0, 5, 2, 0, 1, -1.0, out_r, out_g, out_b);
  if (use_medium == 1) {
    out_r *= texelFetch(keep_r, c, 0);
    out_g *= texelFetch(keep_g, c, 0);
    out_b *= texelFetch(keep_b, c, 0);
  }
  imageStore(dst_r, c, out_r);
  imageStore(dst_g, c, out_g);
  imageStore(dst_b, c, out_b);
  ivec3 cg = ivec3(c.x + n, c.yz), cb = ivec3(c.x + 2 * n, c.yz);
  imageStore(acc, c, imageLoad(acc, c) + out_r);
  imageStore(acc, cg, imageLoad(acc, cg) + out_g);
  imageStore(acc, cb, imageLoad(acc, cb) + out_b);
}
#endif

#ifdef LPV_GATHER
/* The indirect gather of core/methods/lpv.py indirect_rays, the same samples in float32.
 * Per pixel: `steps` uniform samples t = t0 + (i + off) dt on the medium interval (clipped by
 * the first opaque hit), off the pixel's offset (pixel_off: numpy's noise.pixel_offsets, one
 * texel per pixel); T before each sample from the sum of sigma_t dt, stopping below
 * `threshold`. A sample with media adds
 *
 *   T sum_m dens_m sigma_s,m max(0, L_0 Y00 + g_m L_1 . Y1 d) step_weight(sigma_t, dt)
 *
 * (sh.phase_convolved), L the radiance SH of the cascades blended finest first
 * (lpv.radiance_sh: trilinear over the cell centres, zero outside, divided by h^2); a
 * surface hit p with normal n and albedo rho adds rho / pi max(0, lobe(-n) . L(p + h0 / 2 n)) T.
 * sh_r/g/b: the accumulated intensities per channel, cascade k at z in [k n, (k + 1) n);
 * cascade_info texel k: (origin, h). */

const float Y00 = 0.28209479177387814;
const float Y1 = 0.4886025119029199;
const float COS_C0 = 0.886226925452758;
const float COS_C1 = 1.0233267079464885;

vec4 cell_sh(int channel, ivec3 p)
{
  if (channel == 0) return texelFetch(sh_r, p, 0);
  if (channel == 1) return texelFetch(sh_g, p, 0);
  return texelFetch(sh_b, p, 0);
}

/* lpv_propagation.sample of cascade k at x for the three channels (Lr, Lg, Lb), scaled by s */
void sample_cascade(int k, vec3 u, float s, inout vec4 lr, inout vec4 lg, inout vec4 lb)
{
  vec3 v = clamp(u + 0.5, vec3(0.0), vec3(float(n) + 1.0 - 1e-6));  /* padded coordinates */
  ivec3 i0 = ivec3(floor(v));
  vec3 f = v - vec3(i0);
  for (int corner = 0; corner < 8; corner++) {
    ivec3 c = ivec3(corner & 1, (corner >> 1) & 1, (corner >> 2) & 1);
    ivec3 cell = min(i0 + c, ivec3(n + 1)) - 1;
    if (any(lessThan(cell, ivec3(0))) || any(greaterThanEqual(cell, ivec3(n)))) {
      continue;
    }
    vec3 wv = mix(1.0 - f, f, vec3(c));
    float w = s * wv.x * wv.y * wv.z;
    ivec3 at = ivec3(cell.xy, cell.z + k * n);
    lr += w * cell_sh(0, at);
    lg += w * cell_sh(1, at);
    lb += w * cell_sh(2, at);
  }
}

/* lpv.radiance_sh: the radiance SH (I / h^2) at x, cascades blended finest first */
void radiance_sh(vec3 x, out vec4 lr, out vec4 lg, out vec4 lb)
{
  lr = vec4(0.0);
  lg = vec4(0.0);
  lb = vec4(0.0);
  float left = 1.0;
  for (int k = 0; k < cascades; k++) {
    vec4 info = texelFetch(cascade_info, ivec2(k, 0), 0);
    vec3 u = (x - info.xyz) / info.w;
    float w = left;
    if (k < cascades - 1) {
      vec3 m = min(u, float(n) - u);
      w = left * clamp((min(min(m.x, m.y), m.z) - blend_start) / blend_width, 0.0, 1.0);
    }
    if (w > 0.0) {
      sample_cascade(k, u, w / (info.w * info.w), lr, lg, lb);
    }
    left -= w;
  }
}

void main()
{
  ivec2 gid = ivec2(gl_GlobalInvocationID.xy);
  if (gid.x >= int(scene.resolution.x) || gid.y >= int(scene.resolution.y)) {
    return;
  }
  float off = texelFetch(pixel_off, gid, 0).r;
  vec3 o, d;
  camera_ray(invocation_pixel(gid, vec2(0.5)), o, d);
  vec3 normal, albedo;
  float t_hit = opaque_surface(o, d, normal, albedo);
  vec2 ti = medium_interval(o, d, t_hit);
  int n_media = int(scene.counts.x);
  vec3 L = vec3(0.0);
  vec3 tau = vec3(0.0);
  vec4 lr, lg, lb;
  if (ti.y > ti.x) {
    float dt = (ti.y - ti.x) / float(steps);
    vec4 b = vec4(Y00, Y1 * d);
    for (int i = 0; i < steps; i++) {
      vec3 x = o + (ti.x + (float(i) + off) * dt) * d;
      float dens[MAX_MEDIA];
      float dsum = 0.0;
      vec3 sig_t = vec3(0.0);
      for (int m = 0; m < n_media; m++) {
        dens[m] = medium_density(m, x);
        dsum += dens[m];
        sig_t += dens[m] * (scene.media[m].sigma_s.rgb + scene.media[m].sigma_a.rgb);
      }
      vec3 T = exp(-tau);
      if (max3(T) < threshold) {
        break;
      }
      tau += sig_t * dt;
      if (dsum <= 0.0) {
        continue;
      }
      radiance_sh(x, lr, lg, lb);
      vec3 S = vec3(0.0);
      for (int m = 0; m < n_media; m++) {
        vec4 bg = vec4(b.x, scene.media[m].kind.y * b.yzw);
        S += dens[m] * scene.media[m].sigma_s.rgb * max(vec3(dot(bg, lr), dot(bg, lg), dot(bg, lb)), vec3(0.0));
      }
      L += T * S * step_weight(sig_t, dt);
    }
  }
  if (t_hit < 0.5 * INF) {
    radiance_sh(o + t_hit * d + 0.5 * surface_offset * normal, lr, lg, lb);
    vec4 lobe = vec4(COS_C0, -COS_C1 * normal);
    vec3 e = max(vec3(dot(lobe, lr), dot(lobe, lg), dot(lobe, lb)), vec3(0.0));
    L += albedo / PI * e * exp(-tau);
  }
  imageStore(out_img, gid, vec4(L, 1.0));
}
#endif

#ifdef LPV_CAMERA_SIDE
/* core/methods/lpv.py camera_side, per surfel (one invocation each, surfel k at texel
 * (k % ROW_SURFELS, k / ROW_SURFELS) of surfel_pos / surfel_nrm): kept (1) when for some
 * viewpoint v (view_points texel j) in front of it (dot(v - x, n) > 0) the segment from v to
 * q = x + h / 2 n meets no opaque triangle before q (t >= |q - v| (1 - 1e-6)). */
void main()
{
  ivec2 at = ivec2(gl_GlobalInvocationID.xy);
  int k = at.y * ROW_SURFELS + at.x;
  if (at.x >= ROW_SURFELS || k >= surfels) {
    return;
  }
  vec3 x = texelFetch(surfel_pos, at, 0).xyz;
  vec3 nrm = texelFetch(surfel_nrm, at, 0).xyz;
  vec3 q = x + 0.5 * half_offset * nrm;
  float keep = 0.0;
  for (int j = 0; j < viewpoints && keep == 0.0; j++) {
    vec3 v = texelFetch(view_points, ivec2(j, 0), 0).xyz;
    if (dot(v - x, nrm) <= 0.0) {
      continue;
    }
    vec3 d = q - v;
    float dist = length(d);
    dist = dist > 0.0 ? dist : 1.0;
    if (opaque_hit(v, d / dist) >= dist * (1.0 - 1e-6)) {
      keep = 1.0;
    }
  }
  imageStore(kept, at, vec4(keep));
}
#endif
