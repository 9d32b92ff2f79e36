/* The billboard pass (gpu_shaders/billboard_pass.py): the numpy core is
 * core/numerics/billboards.py splat, whose docstring gives the equations.
 *
 * Instance i (drawn in the order uploaded, first instance cam_pos.w + gl_InstanceID) reads four texels
 * of `instances`: column i % INSTANCE_COLUMNS, rows 4 (i / INSTANCE_COLUMNS) + 0..3 =
 * (position, -), (axis_u, -), (axis_v, sprite), (color, opacity). */

#ifdef PM_VERTEX
vec4 instance_texel(int i, int k)
{
  return texelFetch(instances, ivec2(i % INSTANCE_COLUMNS, 4 * (i / INSTANCE_COLUMNS) + k), 0);
}

void main()
{
  int i = int(cam_pos.w + 0.5) + gl_InstanceID;
  vec3 p = instance_texel(i, 0).xyz;
  vec3 a = instance_texel(i, 1).xyz;
  vec4 b = instance_texel(i, 2);
  vec4 c = instance_texel(i, 3);
  vec3 world = p + corner.x * a + corner.y * b.xyz;
  v_uv = 0.5 * corner + 0.5;
  /* view depth is linear over the plane: perspective-correct interpolation is exact */
  v_depth = dot(cam_fwd.xyz, world - cam_pos.xyz);
  v_color = c;
  v_sprite = b.w;
  gl_Position = view_proj * vec4(world, 1.0);
}
#endif

#ifdef PM_FRAGMENT
/* bilinear premultiplied RGBA of tile `tile` at (u, v) in [0, 1], texel centres at i + 1/2,
 * clamped to the tile (SpriteSheet.sample) */
vec4 sprite_sample(int tile, vec2 uv)
{
  ivec2 tiles = ivec2(sheet_info.xy);
  ivec2 size = ivec2(sheet_info.zw);
  ivec2 origin = ivec2(tile % tiles.x, tile / tiles.x) * size;
  vec2 x = clamp(uv * vec2(size) - 0.5, vec2(0.0), vec2(size) - 1.0);
  ivec2 i0 = ivec2(floor(x));
  vec2 f = x - vec2(i0);
  ivec2 i1 = min(i0 + 1, size - 1);
  vec4 t00 = texelFetch(sheet, origin + ivec2(i0.x, i0.y), 0);
  vec4 t10 = texelFetch(sheet, origin + ivec2(i1.x, i0.y), 0);
  vec4 t01 = texelFetch(sheet, origin + ivec2(i0.x, i1.y), 0);
  vec4 t11 = texelFetch(sheet, origin + ivec2(i1.x, i1.y), 0);
  return mix(mix(t00, t10, f.x), mix(t01, t11, f.x), f.y);
}

float soft_factor(float gap)
{
  int mode = int(settings.y);
  if (mode == 0) {
    return gap > 0.0 ? 1.0 : 0.0;
  }
  float d = clamp(gap * settings.z, 0.0, 1.0);
  if (mode == 1) {
    return d;
  }
  float p = settings.w;
  return d < 0.5 ? 0.5 * pow(2.0 * d, p) : 1.0 - 0.5 * pow(2.0 * (1.0 - d), p);
}

void main()
{
  vec4 s = sprite_sample(int(v_sprite + 0.5), v_uv);
  float op = v_color.w;
  float alpha;
  vec3 rgb;
  if (settings.x < 0.5) {
    alpha = op * s.a;
    rgb = v_color.rgb * s.rgb * op;
  }
  else {
    alpha = 1.0 - exp(-op * s.a);
    rgb = v_color.rgb * alpha;
  }
  /* a 1x1 depth texture stands for "no opaque surface" everywhere */
  ivec2 depth_texel = min(ivec2(gl_FragCoord.xy), textureSize(scene_depth, 0) - 1);
  float zs = texelFetch(scene_depth, depth_texel, 0).r;
  float f = soft_factor(zs - v_depth);
  frag_color = vec4(rgb * f, alpha * f);
}
#endif
