/* Throughput probe (gpu_shaders/throughput.py). mode 0: `count` trilinear fetches from a
 * 3D texture per invocation, along a ray through the volume like a march's samples (each
 * fetch independent of the last, so the loop measures fetch rate, not latency); mode 1:
 * `count` rounds of 4 independent fused multiply-adds (ALU rate). The sum is stored so the
 * compiler cannot drop the work. */
void main()
{
  ivec2 gid = ivec2(gl_GlobalInvocationID.xy);
  vec2 uv = (vec2(gid) + 0.5) / vec2(size);
  vec4 acc = vec4(0.0);
  if (mode == 0) {
    vec3 o = vec3(uv, 0.0);
    vec3 d = vec3(0.37, -0.21, 1.0) / float(count);
    for (int i = 0; i < count; i++) {
      acc.x += texture(grid, o + float(i) * d).r;
    }
  }
  else {
    vec4 a = vec4(uv, uv.yx) * 1e-3;
    vec4 m = vec4(0.999, 0.998, 0.997, 0.996);
    for (int i = 0; i < count; i++) {
      a = a * m + vec4(1e-4);
    }
    acc = a;
  }
  imageStore(result, gid, acc);
}
