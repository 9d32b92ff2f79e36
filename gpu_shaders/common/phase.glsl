/* Phase functions (1/sr), mirroring core/numerics/phase.py. cos_theta = dot(w_l, -d) between the
 * direction light travels before and after scattering; with to_light the unit vector from
 * the point to the light and d the camera ray direction, cos_theta = dot(to_light, d). */
#define ISOTROPIC_PHASE 0.07957747154594767

/* core/numerics/phase.py henyey_greenstein: (1 - g^2) / (4 pi (1 + g^2 - 2 g cos)^(3/2)). */
float henyey_greenstein(float cos_theta, float g)
{
  if (g == 0.0) {
    return ISOTROPIC_PHASE;
  }
  float denom = 1.0 + g * g - 2.0 * g * cos_theta;
  return (1.0 - g * g) / (12.566370614359172 * denom * sqrt(denom));
}

/* core/numerics/phase.py's other phases, by their code (x: PHASE_*, yzw: parameters;
 * Mie's x is 3 + w_D): Rayleigh 3/(16 pi)(1 + c^2); Draine HG(g)(1 + a c^2)/(1 + a(1 + 2g^2)/3);
 * Mie (1 - w_D) HG(g_HG) + w_D Draine(g_D, alpha); Fournier-Forand with (n, v, k). */
float draine_phase(float c, float g, float alpha)
{
  return henyey_greenstein(c, g) * (1.0 + alpha * c * c) / (1.0 + alpha * (1.0 + 2.0 * g * g) / 3.0);
}

float fournier_forand_phase(float c, float n, float v, float k)
{
  if (abs(c) >= 1.0) {
    return 0.0;
  }
  float s2 = max(0.5 * (1.0 - c), 1e-12);
  float delta = 4.0 * s2 / (3.0 * (n - 1.0) * (n - 1.0));
  float dv = pow(delta, v);
  float md = 1.0 - delta;
  float mdv = 1.0 - dv;
  float p;
  if (abs(md) < 1e-3) {
    p = v * ((v - 1.0) - (v + 1.0) / s2) / 25.132741228718345
        + v * (v + 1.0) * md * (2.0 * (v - 1.0) - (2.0 * v + 1.0) / s2) / 75.39822368615503;
  }
  else {
    p = (v * md - mdv + (delta * mdv - v * md) / s2) / (12.566370614359172 * md * md * dv);
  }
  return p + k / 50.26548245743669 * (3.0 * c * c - 1.0);
}

/* The phase of kind `kind` (floor(code.x)); a compile-time constant kind folds the branches
 * away (common/march.glsl scatter_coef with PHASE_KINDS defined). */
float phase_of_kind(int kind, vec4 code, float g, float c)
{
  if (kind == 1) {
    return 0.05968310365946075 * (1.0 + c * c);
  }
  if (kind == 2) {
    return draine_phase(c, code.y, code.z);
  }
  if (kind == 3) {
    float w = fract(code.x);
    return (1.0 - w) * henyey_greenstein(c, code.y) + w * draine_phase(c, code.z, code.w);
  }
  if (kind == 4) {
    return fournier_forand_phase(c, code.y, code.z, code.w);
  }
  return henyey_greenstein(c, g);
}

float phase_eval(vec4 code, float g, float c)
{
  return phase_of_kind(int(floor(code.x)), code, g, c);
}
