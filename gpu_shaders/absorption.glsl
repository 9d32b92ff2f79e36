/* absorption: L = 1 - T per channel, alpha = 1 - mean(T); core/absorption.py.
 * Midpoint samples t0 + (i + 0.5) dt, the same as core/marching.py. */
void main()
{
  ivec2 gid = ivec2(gl_GlobalInvocationID.xy);
  if (gid.x >= int(scene.resolution.x) || gid.y >= int(scene.resolution.y)) {
    return;
  }
  vec3 o, d;
  camera_ray(invocation_pixel(gid, vec2(0.5)), o, d);
  vec2 t = medium_interval(o, d, opaque_hit(o, d));
  float len = max(t.y - t.x, 0.0);
  float dt = len / float(steps);
  vec3 tau = vec3(0.0);
  if (len > 0.0) {
    for (int i = 0; i < steps; i++) {
      tau += extinction(o + (t.x + (float(i) + 0.5) * dt) * d);
    }
  }
  vec3 T = exp(-tau * dt);
  imageStore(result, gid, vec4(1.0 - T, 1.0 - (T.r + T.g + T.b) / 3.0));
}
