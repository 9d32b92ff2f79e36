/* Scene uniform block, mirrored by gpu_shaders/scene_block.py (vec4s and mat4s only, std140).
 * Units: metres, 1/m, W/sr (point and spot intensity), W/m^2 (sun irradiance). */
#define MAX_MEDIA 4
#define MAX_LIGHTS 160 /* gpu_shaders/scene_block.py MAX_LIGHTS */
#define KIND_BOX 0
#define KIND_SPHERE 1
#define KIND_GRID 2
#define KIND_NOISE 3
#define LIGHT_SUN 0
#define LIGHT_POINT 1
#define LIGHT_SPOT 2
#define LIGHT_AREA_POINT 3 /* core/model/area_lights.py: a point with a one-sided cosine lobe */

struct MediumData {
  vec4 kind;     /* x: KIND_*, y: HG g, z: density value (box, sphere), w: sphere falloff */
  vec4 sigma_s;  /* rgb, 1/m per unit density */
  vec4 sigma_a;
  vec4 lo;       /* world bounds */
  vec4 hi;
  vec4 sphere;   /* sphere: centre xyz, radius w; noise: cell, seed, octaves, cutoff */
  mat4 world_to_index;
  vec4 grid_size; /* nx, ny, nz (padded) */
  vec4 emission; /* rgb, W/(m^3 sr) per unit density (core/model/media.py Medium.emission) */
  vec4 phase;    /* x: PHASE_* (core/numerics/phase.py code), yzw: its parameters */
};

struct LightData {
  vec4 kind;      /* x: LIGHT_*, y: cos(spot half angle), z: blend band (1 - cos) * blend */
  vec4 position;
  vec4 direction; /* sun and spot: direction light travels; area point: the emitter normal */
  vec4 radiance;  /* sun: irradiance W/m^2; point, spot: intensity W/sr */
};

struct SceneData {
  vec4 cam_origin;
  vec4 pix_col0;   /* columns of the pixel-to-direction matrix (core/model/camera.py) */
  vec4 pix_col1;
  vec4 pix_col2;
  vec4 resolution; /* width, height, clip_start, clip_end */
  vec4 background;
  vec4 counts;     /* media, lights, triangles */
  vec4 bounds_lo;  /* union of the media boxes */
  vec4 bounds_hi;
  MediumData media[MAX_MEDIA];
  LightData lights[MAX_LIGHTS];
  vec4 tile;       /* x0, y0 (row from the top) of this image in the full image, full width, height */
};
