/* vpl: the VPL gather of core/numerics/vpl_gather.py march_indirect, the same samples in float32.
 *
 * Per pixel: gather_steps midpoint samples on the medium interval (clipped by the first opaque
 * hit), T before each from the midpoint sum of sigma_t dt, stopping below `threshold`. A sample x
 * of world group g (pcg_hash of floor(x / cell) mod groups) gathers the VPLs of its group in this
 * dispatch's window [start_g + k_begin, min(start_g + k_begin + k_count, end_g)) (vpl_range, one
 * texel per group), each with a short midpoint transmittance march of tr_steps samples:
 *
 *   base = p_k(dot(w_in, w)) Phi_k exp(-tau) / max(r^2, floor2_k),
 *   S += sum_m dens_m sigma_s,m p_m(dot(w, -d)) base,  J += sigma_s(x) / (4 pi) base,
 *
 * times `groups`; the compensation adds h a f (J + j_d) / (1 - h a f) (comp_f = f(clamp), 0 when
 * off; h = homogeneity(x) at the clamp radius clamp_mfp / sigma_t(x); j_d the isotropic direct
 * source, light-marched, only in the first dispatch). Sums
 * accumulate over dispatches in acc_l (rgb: radiance, a: sum of lum t) and acc_d (r: sum of lum,
 * lum the channel mean of a sample's contribution: the blur's mean scattering depth).
 *
 * VPL texture (3 texels per VPL, ROW_VPLS VPLs a row): (position, g), (flux, floor2), (w_in, 0). */

vec3 vpl_transmittance(vec3 y, vec3 v, float r)
{
  vec3 tau = vec3(0.0);
  for (int j = 0; j < tr_steps; j++) {
    tau += extinction(y + ((float(j) + 0.5) / float(tr_steps)) * v);
  }
  return exp(-tau * (r / float(tr_steps)));
}

/* vpl_gather.homogeneity: mean over 14 directions (axes, cube diagonals) of
 * min(1, sigma_t(x + r_c w / 2) / sigma_t(x)), r_c = clamp_mfp / sigma_t(x), channel means. */
float homogeneity(vec3 x, float sig)
{
  if (sig <= 0.0) {
    return 0.0;
  }
  float half_rc = 0.5 * clamp_mfp / sig;
  float h = 0.0;
  for (int i = 0; i < 14; i++) {
    vec3 w;
    if (i < 6) {
      w = vec3(0.0);
      w[i % 3] = i < 3 ? 1.0 : -1.0;
    }
    else {
      int j = i - 6;
      w = vec3((j & 4) != 0 ? 1.0 : -1.0, (j & 2) != 0 ? 1.0 : -1.0, (j & 1) != 0 ? 1.0 : -1.0) * 0.57735027;
    }
    vec3 e = extinction(x + half_rc * w);
    h += min(1.0, (e.r + e.g + e.b) / (3.0 * sig));
  }
  return h / 14.0;
}

int world_group(vec3 x)
{
  if (groups <= 1) {
    return 0;
  }
  ivec3 c = ivec3(floor(x / cell));
  uint h = pcg_hash(uint(c.x) ^ pcg_hash(uint(c.y) ^ pcg_hash(uint(c.z))));
  return int(h % uint(groups));
}

void main()
{
  ivec2 gid = ivec2(gl_GlobalInvocationID.xy);
  if (gid.x >= int(scene.resolution.x) || gid.y >= int(scene.resolution.y)) {
    return;
  }
  vec4 acc = first_pass == 1 ? vec4(0.0) : imageLoad(acc_l, gid);
  vec4 acc2 = first_pass == 1 ? vec4(0.0) : imageLoad(acc_d, gid);
  vec3 o, d;
  camera_ray(invocation_pixel(gid, vec2(0.5)), o, d);
  vec2 ti = medium_interval(o, d, opaque_hit(o, d));
  int n_media = int(scene.counts.x);
  int n_lights = int(scene.counts.y);
  if (ti.y > ti.x) {
    float dt = (ti.y - ti.x) / float(gather_steps);
    vec3 tau = vec3(0.0);
    for (int i = 0; i < gather_steps; i++) {
      float t = ti.x + (float(i) + 0.5) * dt;
      vec3 x = o + t * d;
      float dens[MAX_MEDIA];
      vec3 sig_t = vec3(0.0);
      vec3 sig_s = vec3(0.0);
      for (int m = 0; m < n_media; m++) {
        dens[m] = medium_density(m, x);
        sig_s += dens[m] * scene.media[m].sigma_s.rgb;
        sig_t += dens[m] * (scene.media[m].sigma_s.rgb + scene.media[m].sigma_a.rgb);
      }
      vec3 T = exp(-tau);
      tau += sig_t * dt;
      if (max3(T) < threshold) {
        break;
      }
      if (max3(sig_s) <= 0.0) {
        continue;
      }
      int g = world_group(x);
      vec4 range = texelFetch(vpl_range, ivec2(g, 0), 0);
      int kb = int(range.x) + k_begin;
      int ke = min(kb + k_count, int(range.y));
      vec3 S = vec3(0.0);
      vec3 J = vec3(0.0);
      for (int k = kb; k < ke; k++) {
        ivec2 at = ivec2(3 * (k % ROW_VPLS), k / ROW_VPLS);
        vec4 a0 = texelFetch(vpl_data, at, 0);
        vec4 a1 = texelFetch(vpl_data, at + ivec2(1, 0), 0);
        vec4 a2 = texelFetch(vpl_data, at + ivec2(2, 0), 0);
        vec3 v = x - a0.xyz;
        float r2 = dot(v, v);
        float r = sqrt(r2);
        vec3 w = v / max(r, 1e-30);
        vec3 base = henyey_greenstein(dot(a2.xyz, w), a0.w) / max(r2, a1.w) * a1.rgb *
                    vpl_transmittance(a0.xyz, v, r);
        float cos_cam = -dot(w, d);
        for (int m = 0; m < n_media; m++) {
          S += dens[m] * scene.media[m].sigma_s.rgb * henyey_greenstein(cos_cam, scene.media[m].kind.y) * base;
        }
        J += base;
      }
      S *= float(groups);
      J *= sig_s * (float(groups) / (4.0 * PI));
      if (comp_f > 0.0) {
        vec3 af = sig_s / max(sig_t, vec3(1e-30)) * comp_f * homogeneity(x, (sig_t.r + sig_t.g + sig_t.b) / 3.0);
        vec3 src = J;
        if (first_pass == 1) {
          vec3 jd = vec3(0.0);
          for (int l = 0; l < n_lights; l++) {
            vec3 to_light;
            float dist;
            vec3 e = light_incident(l, x, to_light, dist);
            jd += e * light_transmittance(x, to_light, dist, light_steps, 0.5);
          }
          src += jd * sig_s / (4.0 * PI);
        }
        S += af * src / (1.0 - af);
      }
      vec3 contrib = S * T * step_weight(sig_t, dt);
      float lum = (contrib.r + contrib.g + contrib.b) / 3.0;
      acc.rgb += contrib;
      acc.a += lum * t;
      acc2.r += lum;
    }
  }
  imageStore(acc_l, gid, acc);
  imageStore(acc_d, gid, acc2);
}
