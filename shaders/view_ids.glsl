// View pass: the DEM mesh rasterised from the camera in distorted photo geometry.
// Output: triangle id + 1 per pixel (0 = nothing), depth = z_cam / far.
// The mesh has no buffers: vertex k belongs to triangle k / 3 of the grid numbering in
// glmono/terrain.py, so gl_PrimitiveID is the triangle id.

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

const ivec2 CORNERS[6] = ivec2[6](ivec2(0, 0), ivec2(0, 1), ivec2(1, 1),   // half 0
                                  ivec2(0, 0), ivec2(1, 1), ivec2(1, 0));  // half 1
                                  // (column offset, row offset)
void main() {
    int tri = gl_VertexID / 3;
    int corner = gl_VertexID - 3 * tri;
    int cell = tri / 2;
    int half_ = tri - 2 * cell;
    ivec2 rc = ivec2(cell % (grid_cols - 1), cell / (grid_cols - 1));  // (col, row)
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
}
#endif

#if defined FRAGMENT_SHADER
in float v_depth;
out uint triangle;
void main() {
    triangle = uint(gl_PrimitiveID) + 1u;
    gl_FragDepth = clamp(v_depth / far_m, 0.0, 1.0);
}
#endif
