// View pass: the DEM mesh rasterised from the camera in distorted photo geometry.
// Output per pixel: the triangle's code + 1 in bits 0-30 (0 = nothing), where code =
// row << 16 | col << 1 | half (the cell's row and column and the half of the cell as in
// glmono/terrain.py; shifts decode it, no integer division), and in bit 31 a flag set
// where the triangle spans more than ~2 pixels (only there can the straight edges of the
// rasterised triangle differ measurably from the curved edges that distortion makes);
// depth = z_cam / far.
// The mesh has no buffers: it is drawn instanced, one instance per row of cells
// (gl_InstanceID = row), 6 vertices per cell (gl_VertexID / 6 = column).

#include "camera.glsl"

uniform sampler2D heights;   // RG32F (cols x rows): height - origin z (.r); NaN = hole
uniform vec2 grid_origin;    // centre of cell (0, 0) relative to the local origin
uniform vec2 grid_step;      // (dx, -dy)
uniform int grid_cols;
uniform vec4 tile;           // u0 - 0.5, v0 - 0.5, width, height of the tile in pixels
uniform float near_m;
uniform float far_m;

#if defined VERTEX_SHADER
out float v_depth;
out vec2 v_ground;
flat out uint v_code;

const ivec2 CORNERS[6] = ivec2[6](ivec2(0, 0), ivec2(0, 1), ivec2(1, 1),   // half 0
                                  ivec2(0, 0), ivec2(1, 1), ivec2(1, 0));  // half 1
                                  // (column offset, row offset)
void main() {
    int col = gl_VertexID / 6;
    int k = gl_VertexID - 6 * col;
    int half_ = k / 3;
    int corner = k - 3 * half_;
    ivec2 rc = ivec2(col, gl_InstanceID);  // (col, row)
    v_code = uint(gl_InstanceID) << 16 | uint(col) << 1 | uint(half_);
    bool hole = false;
    for (int i = 0; i < 3; i++) {
        hole = hole || isnan(texelFetch(heights, rc + CORNERS[3 * half_ + i], 0).r);
    }
    ivec2 o = CORNERS[3 * half_ + corner];
    ivec2 cr = rc + o;
    vec3 p = vec3(grid_origin + vec2(cr) * grid_step, texelFetch(heights, cr, 0).r);
    vec3 pc = cam_R * (cam_apparent(p) - cam_C);
    vec3 h = cam_image_h(pc);
    float w = pc.z;
    vec2 ndc_w = 2.0 * (h.xy - tile.xy * w) / tile.zw - w;   // ndc * w, v down = row up
    float z_clip = (w * (far_m + near_m) - 2.0 * far_m * near_m) / (far_m - near_m);
    gl_Position = hole ? vec4(2.0, 2.0, 2.0, 1.0) : vec4(ndc_w, z_clip, w);
    v_depth = w;
    v_ground = p.xy;
}
#endif

#if defined FRAGMENT_SHADER
in float v_depth;
in vec2 v_ground;
flat in uint v_code;
out uint triangle;
void main() {
    // ground distance covered by one pixel step here vs the cell size
    vec2 gx = dFdx(v_ground), gy = dFdy(v_ground);
    float footprint = max(length(gx), length(gy));
    bool large = footprint < 0.5 * min(abs(grid_step.x), abs(grid_step.y));
    triangle = (v_code + 1u) | (large ? 0x80000000u : 0u);
    gl_FragDepth = clamp(v_depth / far_m, 0.0, 1.0);
}
#endif
