/* What the shadow providers (shadowmap.glsl, dsm.glsl, tfm.glsl) share, compiled before them:
 * a point's window and depth in light l's map (the shadow_lights rows, layout in
 * shadowmap.glsl), and the bilinear blend of a per-texel function over the four nearest
 * texels (core/numerics/shadow_maps.py texel_filter). */

/* Window (texels, a map of `size` per side) of world point q in light l's map; z its
 * linear light depth (metres). */
vec2 light_window(int l, vec3 q, int size, out float z)
{
  mat4 vp = mat4(texelFetch(shadow_lights, ivec2(6 * l, 0), 0), texelFetch(shadow_lights, ivec2(6 * l + 1, 0), 0),
                 texelFetch(shadow_lights, ivec2(6 * l + 2, 0), 0), texelFetch(shadow_lights, ivec2(6 * l + 3, 0), 0));
  vec4 row = texelFetch(shadow_lights, ivec2(6 * l + 4, 0), 0);
  vec4 c = vp * vec4(q, 1.0);
  z = dot(row.xyz, q) + row.w;
  return (c.xy / c.w * 0.5 + 0.5) * float(size);
}

/* x lifted `lift` texels of light l's map along lift_dir (surfaces: one texel off along
 * the normal); a perspective map's texel grows with depth. */
vec3 light_lift(int l, vec3 x, vec3 lift_dir, float lift)
{
  vec4 info = texelFetch(shadow_lights, ivec2(6 * l + 5, 0), 0);
  vec4 row = texelFetch(shadow_lights, ivec2(6 * l + 4, 0), 0);
  float texel_at_x = info.y * (info.z > 0.5 ? max(dot(row.xyz, x) + row.w, 0.0) : 1.0);
  return x + lift_dir * (lift * texel_at_x);
}

/* FN(SLOT, ivec2 texel, Z) blended over the four texels nearest window WIN (GL LINEAR). */
#define TEXEL_BILINEAR(FN, SLOT, WIN, Z, OUT) \
  { \
    vec2 p_ = (WIN) - 0.5; \
    vec2 base_ = floor(p_); \
    vec2 f_ = p_ - base_; \
    ivec2 ij_ = ivec2(base_); \
    OUT = (1.0 - f_.x) * (1.0 - f_.y) * FN(SLOT, ij_, Z) + f_.x * (1.0 - f_.y) * FN(SLOT, ij_ + ivec2(1, 0), Z) + \
          (1.0 - f_.x) * f_.y * FN(SLOT, ij_ + ivec2(0, 1), Z) + f_.x * f_.y * FN(SLOT, ij_ + ivec2(1, 1), Z); \
  }
