// View pass: the DEM mesh rasterised from the camera in distorted photo geometry.
// Output per pixel: the triangle's code + 1 in bits 0-30 (0 = nothing), where code =
// row << 16 | col << 1 | half (the cell's row and column and the half of the cell as in
// glmono/terrain.py; shifts decode it, no integer division), and in bit 31 a flag set
// where the triangle spans more than ~2 pixels (only there can the straight edges of the
// rasterised triangle differ measurably from the curved edges that distortion makes:
// large_px, from glmono.gl.passes.large_triangle_px);
// depth = z_cam / far.
// The mesh is drawn instanced, one instance per row of cells (gl_InstanceID = row), with
// one index buffer shared by all rows: index c < cols is the centre (row, c), index
// cols + c the centre (row + 1, c); triangle 2 c + half of a row is half `half` of cell
// c, so gl_PrimitiveID (counted per instance) is col << 1 | half. Shared vertices are
// shaded once. A vertex without height (a hole), or inside the camera's clearance
// (camera.glsl's cam_cleared), gets a clip distance of -1e30: every triangle touching it
// is clipped to nothing.

#include "camera.glsl"

uniform sampler2D heights;   // RG32F (cols x rows): height - origin z (.r); NaN = hole
uniform vec2 grid_origin;    // centre of cell (0, 0) relative to the local origin
uniform vec2 grid_step;      // (dx, -dy)
uniform int grid_cols;
uniform vec4 tile;           // u0 - 0.5, v0 - 0.5, width, height of the tile in pixels
uniform float near_m;
uniform float far_m;
uniform float large_px;      // triangles wider than this (pixels) are flagged large

#if defined VERTEX_SHADER
out float v_depth;
out vec2 v_ground;
flat out uint v_row;

void main() {
    bool lower = gl_VertexID >= grid_cols;
    ivec2 cr = ivec2(lower ? gl_VertexID - grid_cols : gl_VertexID,
                     gl_InstanceID + (lower ? 1 : 0));   // (col, row) of the centre
    float z = texelFetch(heights, cr, 0).r;
    vec2 xy = grid_origin + vec2(cr) * grid_step;
    bool hole = isnan(z) || cam_cleared(xy);
    vec3 p = vec3(xy, hole ? 0.0 : z);
    vec3 pc = cam_R * (cam_apparent(p) - cam_C);
    vec3 h = cam_image_h(pc);
    float w = pc.z;
    vec2 ndc_w = 2.0 * (h.xy - tile.xy * w) / tile.zw - w;   // ndc * w, v down = row up
    float z_clip = (w * (far_m + near_m) - 2.0 * far_m * near_m) / (far_m - near_m);
    gl_Position = vec4(ndc_w, z_clip, w);
    gl_ClipDistance[0] = hole ? -1.0e30 : 1.0;
    v_depth = w;
    v_ground = p.xy;
    v_row = uint(gl_InstanceID);
}
#endif

#if defined FRAGMENT_SHADER
in float v_depth;
in vec2 v_ground;
flat in uint v_row;
out uint triangle;
void main() {
    // ground distance covered by one pixel step here, in the direction where it is
    // smallest (the smallest singular value of [gx gy]: elongated triangles at grazing
    // view span many pixels along their length), vs the cell size
    vec2 gx = dFdx(v_ground), gy = dFdy(v_ground);
    float a = dot(gx, gx), b = dot(gx, gy), c = dot(gy, gy);
    float footprint = sqrt(max(0.5 * (a + c) - sqrt(0.25 * (a - c) * (a - c) + b * b), 0.0));
    bool large = footprint * large_px < min(abs(grid_step.x), abs(grid_step.y));
    uint code = v_row << 16 | uint(gl_PrimitiveID);
    triangle = (code + 1u) | (large ? 0x80000000u : 0u);
    gl_FragDepth = clamp(v_depth / far_m, 0.0, 1.0);
}
#endif
