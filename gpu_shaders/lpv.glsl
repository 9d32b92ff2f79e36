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
