// One LPV propagation iteration (core/numerics/lpv_propagation.py propagate_once, float32):
// each cell gathers from its 6 neighbours through the 5 faces not shared with the source.
// src_r/g/b: the previous iteration's intensity SH per colour channel (RGBA = Y00, Y1x,
// Y1y, Y1z); geometry: the (n+1)^3 blocking-potential SH, offset half a cell; the result
// goes to dst_* and is added to acc_*.

const float Y00 = 0.28209479177387814;
const float Y1 = 0.4886025119029199;
const float C0 = 0.886226925452758;
const float C1 = 1.0233267079464885;
const float FACE_OPPOSITE = 0.4006696846462392;
const float FACE_SIDE = 0.4234313544367734;
const float PI = 3.141592653589793;

bool outside(ivec3 p) { return any(lessThan(p, ivec3(0))) || any(greaterThanEqual(p, ivec3(n))); }

void main()
{
  ivec3 c = ivec3(gl_GlobalInvocationID);
  if (outside(c)) {
    return;
  }
  vec4 out_r = vec4(0.0), out_g = vec4(0.0), out_b = vec4(0.0);
  for (int k = 0; k < 6; k++) {
    int axis = k / 2;
    int sgn = (k % 2 == 0) ? 1 : -1;
    ivec3 e = ivec3(0);
    e[axis] = sgn;
    ivec3 s = c - e;
    if (outside(s)) {
      continue;
    }
    vec4 sr = texelFetch(src_r, s, 0), sg = texelFetch(src_g, s, 0), sb = texelFetch(src_b, s, 0);
    vec4 occ = vec4(0.0);
    if (use_geometry == 1) {
      // the mean of the four geometry cells around the face shared with the source
      ivec3 base = c;
      if (sgn < 0) {
        base[axis] = c[axis] + 1;
      }
      int b1 = (axis + 1) % 3, b2 = (axis + 2) % 3;
      for (int i = 0; i < 2; i++) {
        for (int j = 0; j < 2; j++) {
          ivec3 g = base;
          g[b1] += i;
          g[b2] += j;
          occ += 0.25 * texelFetch(geometry, g, 0);
        }
      }
    }
    vec3 d = vec3(e);
    for (int f = 0; f < 5; f++) {
      vec3 w = d, nf = d;
      float dw = FACE_OPPOSITE;
      if (f > 0) {
        int j = f - 1;
        int b = (j < 2) ? (axis + 1) % 3 : (axis + 2) % 3;
        vec3 eb = vec3(0.0);
        eb[b] = (j % 2 == 0) ? 1.0 : -1.0;
        w = normalize(d + 0.5 * eb);
        nf = eb;
        dw = FACE_SIDE;
      }
      vec4 y = vec4(Y00, Y1 * w);
      vec3 I = vec3(dot(y, sr), dot(y, sg), dot(y, sb));
      if (clamp_negative == 1) {
        I = max(I, vec3(0.0));
      }
      if (use_geometry == 1) {
        I *= 1.0 - clamp(dot(occ, y), 0.0, 1.0);
      }
      vec4 em = (dw / PI) * vec4(C0, C1 * nf);
      out_r += I.r * em;
      out_g += I.g * em;
      out_b += I.b * em;
    }
  }
  if (use_medium == 1) {
    vec4 k_r = texelFetch(keep_r, c, 0), k_g = texelFetch(keep_g, c, 0), k_b = texelFetch(keep_b, c, 0);
    out_r *= k_r;
    out_g *= k_g;
    out_b *= k_b;
  }
  imageStore(dst_r, c, out_r);
  imageStore(dst_g, c, out_g);
  imageStore(dst_b, c, out_b);
  imageStore(acc_r, c, imageLoad(acc_r, c) + out_r);
  imageStore(acc_g, c, imageLoad(acc_g, c) + out_g);
  imageStore(acc_b, c, imageLoad(acc_b, c) + out_b);
}
