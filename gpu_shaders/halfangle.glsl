/* Half-angle slicing (core/methods/halfangle.py): the light buffer's frame and lookups.
 * ha_data (RGBA32F, 1 x 6, texelFetch): 0 l (toward the sun), 1 u, 2 w, 3 (u0, w0, su, sw),
 * 4 (n, blur radius in texels along u, along w, index of the sun of this pass),
 * 5 F per medium (the part of sigma_s the light buffer keeps). */

vec4 ha_row(int k)
{
  return texelFetch(ha_data, ivec2(k, 0), 0);
}

/* core/methods/halfangle.py bilinear: buf at continuous texel coordinates g (centres at
 * integers), clamped to the edge, from texelFetch (no sampler filtering involved). */
vec3 bilinear_texels(sampler2D buf, vec2 g, int n)
{
  g = clamp(g, vec2(0.0), vec2(float(n - 1)));
  ivec2 i0 = n > 1 ? min(ivec2(floor(g)), ivec2(n - 2)) : ivec2(0);
  vec2 f = g - vec2(i0);
  ivec2 i1 = min(i0 + 1, ivec2(n - 1));
  vec3 a = texelFetch(buf, i0, 0).rgb * (1.0 - f.x) + texelFetch(buf, ivec2(i1.x, i0.y), 0).rgb * f.x;
  vec3 b = texelFetch(buf, ivec2(i0.x, i1.y), 0).rgb * (1.0 - f.x) + texelFetch(buf, i1, 0).rgb * f.x;
  return a * (1.0 - f.y) + b * f.y;
}

/* sigma_L at x: the extinction the light buffer applies (sigma_t - F sigma_s per medium). */
vec3 light_extinction(vec3 x)
{
  vec4 F = ha_row(5);
  vec3 s = vec3(0.0);
  int n_media = int(scene.counts.x);
  for (int m = 0; m < n_media; m++) {
    s += medium_density(m, x) * (scene.media[m].sigma_s.rgb * (1.0 - F[m]) + scene.media[m].sigma_a.rgb);
  }
  return s;
}

#ifdef LIGHT_PASS
/* The light buffer after slice `slice.x`: the previous buffer (blurred within the cone when
 * blur != 0) times exp(-sigma_L D_L) at the slice's point on this texel's light line. */
void main()
{
  ivec2 tex = ivec2(gl_FragCoord.xy);
  vec3 l = ha_row(0).xyz;
  vec4 g = ha_row(3);
  vec4 b = ha_row(4);
  int n = int(b.x);
  vec3 base = (g.x + (float(tex.x) + 0.5) * g.z) * ha_row(1).xyz + (g.y + (float(tex.y) + 0.5) * g.w) * ha_row(2).xyz;
  vec3 h = axis.xyz;
  vec3 y = base + ((slice.x + dot(h, axis_origin.xyz) - dot(base, h)) / dot(h, l)) * l;
  vec3 sig = vec3(0.0);
  if (all(greaterThanEqual(y, scene.bounds_lo.xyz)) && all(lessThanEqual(y, scene.bounds_hi.xyz))) {
    sig = light_extinction(y);
  }
  vec3 prev;
  if (blur != 0) {
    prev = bilinear_texels(prev_light, vec2(tex), n);
    for (int k = 0; k < 6; k++) {
      float a = float(k) * 1.0471975511965976;
      prev += bilinear_texels(prev_light, vec2(tex) + vec2(cos(a) * b.y, sin(a) * b.z), n);
    }
    prev /= 7.0;
  }
  else {
    prev = texelFetch(prev_light, tex, 0).rgb;
  }
  out_light = vec4(prev * exp(-sig * slice.z), 1.0);
}
#else
/* The eye pass's light provider: the sun of this pass through the light buffer, with half
 * of the sample's own slab (core/methods/halfangle.py sun_pass). */
vec3 light_at(int l, vec3 x, vec3 to_light, float dist)
{
  vec4 b = ha_row(4);
  if (l != int(b.w)) {
    return vec3(0.0);
  }
  vec4 g = ha_row(3);
  vec2 tc = vec2((dot(x, ha_row(1).xyz) - g.x) / g.z - 0.5, (dot(x, ha_row(2).xyz) - g.y) / g.w - 0.5);
  return bilinear_texels(light_tex, tc, int(b.x)) * exp(-0.5 * light_extinction(x) * slice.w);
}
#endif
