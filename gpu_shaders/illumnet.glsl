/* The illumination network's iteration (gpu_shaders/illumnet.py; the numpy core is
 * core/numerics/illumination_network.py ``step``, whose docstring gives the equations).
 *
 * One texel per network entry e = i D + d (particle i, direction d), entries N D .. N D + D - 1
 * being the sentinel particle (C = 0, B = 0, I = 0, pointing to itself). Entry e lives at texel
 * ((i % P) D + d, i / P); particle i's own data at (i % PART_COLUMNS, i / PART_COLUMNS).
 * A flat entry index is carried as a float (exact below 2^24). */

ivec2 entry_texel(int e)
{
  int i = e / D;
  int d = e - i * D;
  return ivec2((i % P) * D + d, i / P);
}

/* the entry of this invocation, or -1 outside the used texels */
int this_entry()
{
  ivec2 c = ivec2(gl_GlobalInvocationID.xy);
  if (c.x >= P * D) {
    return -1;
  }
  int i = c.y * P + c.x / D;
  if (i > N) {
    return -1;
  }
  return i * D + (c.x % D);
}

#ifdef PASS_SCATTER
/* Q(i, d) = a_i albedo_i sum_d' P(d', d) dw I(i, d') + Q_direct(i, d); the invocation of
 * d = 4 m does d .. d + 3 (phase texel (m, d') holds P(d', 4 m .. 4 m + 3) dw, zero past D),
 * so I(i, d') and the phase are fetched once for four outputs; the others return. */
void main()
{
  int e = this_entry();
  if (e < 0) {
    return;
  }
  int i = e / D;
  int d = e - i * D;
  if (d % 4 != 0) {
    return;
  }
  vec3 s0 = vec3(0.0), s1 = vec3(0.0), s2 = vec3(0.0), s3 = vec3(0.0);
  for (int k = 0; k < D; k++) {
    vec4 w = texelFetch(phase, ivec2(d / 4, k), 0);
    vec3 x = texelFetch(src, entry_texel(i * D + k), 0).rgb;
    s0 += w.x * x;
    s1 += w.y * x;
    s2 += w.z * x;
    s3 += w.w * x;
  }
  vec3 a_alb = texelFetch(part, ivec2(i % PART_COLUMNS, i / PART_COLUMNS), 0).rgb;
  vec3 s[4] = vec3[4](s0, s1, s2, s3);
  for (int j = 0; j < 4 && d + j < D; j++) {
    vec3 q = a_alb * s[j] + texelFetch(qdir, entry_texel(e + j), 0).rgb;
    imageStore(dst, entry_texel(e + j), vec4(q, 0.0));
  }
}
#endif

#ifdef PASS_INIT
/* x_e = C x_ptr + B with C = 1 - a_prev, B = Q(prev), ptr = prev (link: prev entry, C) */
void main()
{
  int e = this_entry();
  if (e < 0) {
    return;
  }
  vec4 l = texelFetch(link, entry_texel(e), 0);
  int p = int(l.x + 0.5);
  imageStore(dst, entry_texel(e), vec4(texelFetch(src, entry_texel(p), 0).rgb, l.y));
  imageStore(dst_ptr, entry_texel(e), vec4(l.x, 0.0, 0.0, 0.0));
}
#endif

#ifdef PASS_JUMP
/* B += C B[ptr], C *= C[ptr], ptr = ptr[ptr] */
void main()
{
  int e = this_entry();
  if (e < 0) {
    return;
  }
  vec4 bc = texelFetch(src, entry_texel(e), 0);
  int p = int(texelFetch(src_ptr, entry_texel(e), 0).r + 0.5);
  vec4 bp = texelFetch(src, entry_texel(p), 0);
  float pp = texelFetch(src_ptr, entry_texel(p), 0).r;
  imageStore(dst, entry_texel(e), vec4(bc.rgb + bc.a * bp.rgb, bc.a * bp.a));
  imageStore(dst_ptr, entry_texel(e), vec4(pp, 0.0, 0.0, 0.0));
}
#endif

#ifdef PASS_FINAL
/* I_new = B + C I[ptr] */
void main()
{
  int e = this_entry();
  if (e < 0) {
    return;
  }
  vec4 bc = texelFetch(src, entry_texel(e), 0);
  int p = int(texelFetch(src_ptr, entry_texel(e), 0).r + 0.5);
  vec3 x = bc.rgb + bc.a * texelFetch(prev_i, entry_texel(p), 0).rgb;
  imageStore(dst, entry_texel(e), vec4(x, 0.0));
}
#endif
