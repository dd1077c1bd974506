// Depth map of the DEM mesh seen from the camera (the orthophoto's and viewshed's
// visibility test), rasterised by a compute shader: one invocation per DEM cell (of the
// bands of cells that may appear in the frame, glmono/frustum.py), its two
// triangles (glmono/terrain.py) projected with the full camera model (camera.glsl) and
// rasterised row by row, keeping the nearest z_cam of each pixel centre with an atomic
// min on the float's bits (positive floats order like their bits). llvmpipe runs compute
// shaders on every core, while its rasteriser sets triangles up on one thread: for a mesh
// of millions of small triangles this is several times faster than drawing it.
//
// Triangles whose pixel bounding box is larger than large_px pixels (near the camera),
// and those that cross the near plane, are not rasterised here but appended (their
// camera-frame vertices) to large_tris; glmono/gl/topdown.py draws them with the GL
// rasteriser (shaders/depth_large.glsl), which clips and is fast for large triangles.
//
// Image: the r32ui view of an R32F texture cleared to 1.0: z_cam / far_m, 1 = no
// terrain; texel (i, j) = photo pixel tile_origin + (i, j), covering [i, i+1) x [j, j+1)
// in tile texel coordinates (pixel centres at + 0.5). Coverage: pixel centres inside the
// triangle, edges included with a tolerance of EDGE_EPS pixels so that neighbours leave
// no gaps (a centre on a shared edge takes the nearer of the two).

#include "camera.glsl"

#define EDGE_EPS 1e-4

layout(local_size_x = 64) in;
layout(r32ui, binding = 0) uniform uimage2D depth_img;
layout(std430, binding = 1) buffer LargeCount { uint large_count; };
layout(std430, binding = 2) buffer LargeTris { float large_tris[]; };
uniform int large_capacity;    // triangles large_tris can hold (9 floats each)
uniform float large_px;        // bounding boxes of more pixels go to large_tris

uniform sampler2D heights;     // RG32F (cols x rows): height - origin z in .r; NaN = hole
uniform vec2 heights_inv_size; // 1 / (cols, rows)
uniform vec2 grid_origin;      // centre of DEM cell (0, 0) relative to the local origin
uniform vec2 grid_step;        // (dx, -dy)
uniform int grid_cols;
uniform int grid_rows;
uniform ivec2 cell_offset;     // (col, row) of the cell of invocation (0, 0)
uniform ivec2 cell_end;        // cells from (col, row) = cell_end on are not drawn
uniform ivec2 tile_origin;     // photo pixel of texel (0, 0)
uniform ivec2 tile_size;       // texels
uniform float far_m;
uniform float near_m;

#if defined COMPUTE_SHADER
vec3 to_camera(vec2 cr, float z) {
    vec3 p = vec3(grid_origin + cr * grid_step, z);
    return cam_R * (cam_apparent(p) - cam_C);
}

// tile texel coordinates (x, y) and z_cam of a camera-frame point in front of the camera
vec3 to_screen(vec3 pc) {
    vec3 h = cam_image_h(pc);
    return vec3(h.xy / h.z - vec2(tile_origin) + 0.5, pc.z);
}

// hand a triangle of camera-frame points over to the GL rasteriser
void append_large(vec3 a, vec3 b, vec3 c) {
    uint k = atomicAdd(large_count, 1u);
    if (k < uint(large_capacity)) {
        uint o = 9u * k;
        large_tris[o] = a.x; large_tris[o + 1u] = a.y; large_tris[o + 2u] = a.z;
        large_tris[o + 3u] = b.x; large_tris[o + 4u] = b.y; large_tris[o + 5u] = b.z;
        large_tris[o + 6u] = c.x; large_tris[o + 7u] = c.y; large_tris[o + 8u] = c.z;
    }
}

// e(p) = cross(q - p0, p - p0) scaled by s: >= 0 inside for the triangle's orientation s
float edge(vec2 p0, vec2 q, vec2 p, float s) {
    return s * ((q.x - p0.x) * (p.y - p0.y) - (q.y - p0.y) * (p.x - p0.x));
}

// A triangle of camera-frame points pa, pb, pc (a, b, c: their to_screen): rasterised
// here when it lies in front of the near plane and covers few pixels, else handed over
// to the GL rasteriser (which clips it).
void raster(vec3 pa, vec3 pb, vec3 pc, vec3 a, vec3 b, vec3 c) {
    if (pa.z <= near_m && pb.z <= near_m && pc.z <= near_m) return;   // behind
    if (pa.z <= near_m || pb.z <= near_m || pc.z <= near_m) {
        append_large(pa, pb, pc);
        return;
    }
    float area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
    if (!(abs(area) > 0.0)) return;                 // degenerate, or not finite
    vec2 lo = min(min(a.xy, b.xy), c.xy), hi = max(max(a.xy, b.xy), c.xy);
    ivec2 p0 = max(ivec2(ceil(lo - 0.5)), ivec2(0));
    ivec2 p1 = min(ivec2(floor(hi - 0.5)), tile_size - 1);
    if (p0.x > p1.x || p0.y > p1.y) return;         // no pixel centre of the tile
    if (float(p1.x - p0.x + 1) * float(p1.y - p0.y + 1) > large_px) {
        append_large(pa, pb, pc);
        return;
    }
    float s = sign(area);
    // tolerance of each edge function: EDGE_EPS pixels times the edge's length
    float ta = EDGE_EPS * length(c.xy - b.xy), tb = EDGE_EPS * length(a.xy - c.xy);
    float tc = EDGE_EPS * length(b.xy - a.xy);
    for (int y = p0.y; y <= p1.y; y++) {
        for (int x = p0.x; x <= p1.x; x++) {
            vec2 p = vec2(x, y) + 0.5;
            float wa = edge(b.xy, c.xy, p, s), wb = edge(c.xy, a.xy, p, s);
            float wc = edge(a.xy, b.xy, p, s);
            if (wa >= -ta && wb >= -tb && wc >= -tc) {
                // perspective-correct: 1 / z is linear in the image
                float z = abs(area) / (wa / a.z + wb / b.z + wc / c.z);
                imageAtomicMin(depth_img, ivec2(x, y), floatBitsToUint(z / far_m));
            }
        }
    }
}

void main() {
    ivec2 cr = ivec2(gl_GlobalInvocationID.xy) + cell_offset;   // the cell's (col, row)
    if (cr.x >= cell_end.x || cr.y >= cell_end.y) return;
    // .w = (c, r), .z = (c + 1, r), .x = (c, r + 1), .y = (c + 1, r + 1)
    vec4 g = textureGather(heights, (vec2(cr) + 1.0) * heights_inv_size, 0);
    vec2 f = vec2(cr);
    vec3 v00 = to_camera(f, g.w), v01 = to_camera(f + vec2(1.0, 0.0), g.z);
    vec3 v10 = to_camera(f + vec2(0.0, 1.0), g.x), v11 = to_camera(f + 1.0, g.y);
    // (meaningless behind the near plane, where no triangle rasterised here uses them)
    vec3 s00 = to_screen(v00), s01 = to_screen(v01), s10 = to_screen(v10);
    vec3 s11 = to_screen(v11);
    // holes: a triangle with a vertex without height, or inside the camera's clearance
    // (camera.glsl's cam_cleared), is not drawn
    vec2 xy = grid_origin + f * grid_step;
    bool h00 = isnan(g.w) || cam_cleared(xy);
    bool h01 = isnan(g.z) || cam_cleared(xy + vec2(grid_step.x, 0.0));
    bool h10 = isnan(g.x) || cam_cleared(xy + vec2(0.0, grid_step.y));
    bool h11 = isnan(g.y) || cam_cleared(xy + grid_step);
    if (!h00 && !h10 && !h11) raster(v00, v10, v11, s00, s10, s11);
    if (!h00 && !h11 && !h01) raster(v00, v11, v01, s00, s11, s01);
}
#endif
