// Exact per-pixel lookup: each photo pixel's true ray (double precision, distortion
// inverted exactly) is intersected with the triangles the view pass saw at and around
// that pixel; the nearest hit wins. Output per pixel: world x, y, z (TRUE height) and
// depth (z_cam, metres) in double precision; NaN where the ray hits nothing.

#include "camera_f64.glsl"
#include "mesh_f64.glsl"

layout(local_size_x = 8, local_size_y = 8) in;

const uint ID_MASK = 0x7FFFFFFFu;  // view-pass ids: bit 31 flags large triangles

uniform usampler2D ids;        // view-pass ids of the view tile and its margin
uniform ivec2 tile_origin;     // photo pixel of ids texel (1, 1)
uniform ivec2 strip_origin;    // photo pixel of this dispatch's first output
uniform ivec2 strip_size;      // width, height of the output strip

uniform dvec3 world_origin;    // the local origin in world coordinates
uniform int point_count;       // > 0: look up the listed points instead of a pixel grid

layout(std430, binding = 0) buffer Out { dvec4 result[]; };
layout(std430, binding = 1) readonly buffer Points { dvec2 points[]; };  // (u, v) pixels

// (column, row) of the grid cell of a view-pass id (code + 1; 0 gives (-1, -1))
ivec2 cell_of(uint id) {
    if (id == 0u) return ivec2(-1, -1);
    uint code = id - 1u;
    return ivec2(int((code >> 1) & 0x7FFFu), int(code >> 16));
}

// the view-pass code of the triangle `half_` of cell (col, row)
uint code_of(ivec2 rc, int half_) {
    return uint(rc.y) << 16 | uint(rc.x) << 1 | uint(half_);
}

// the view-pass triangle `code` (row << 16 | col << 1 | half) hit by the pixel's ray
bool hit_triangle(uint code, dvec3 dir, inout double best_t) {
    ivec2 rc = ivec2(int((code >> 1) & 0x7FFFu), int(code >> 16));
    return mesh_hit(rc, int(code & 1u), dcam_C, dir, dcam_curv, best_t);
}

const double NAN64 = packDouble2x32(uvec2(0u, 0x7FF80000u));

void main() {
    ivec2 g = ivec2(gl_GlobalInvocationID.xy);
    if (g.x >= strip_size.x || g.y >= strip_size.y) return;
    int index = g.y * strip_size.x + g.x;
    dvec2 uv;
    ivec2 pix;
    if (point_count > 0) {  // listed points: the ids of the nearest pixel centre
        if (index >= point_count) return;
        uv = points[index];
        pix = ivec2(floor(uv + 0.5LF));
    } else {
        pix = strip_origin + g;
        uv = dvec2(pix);
    }
    dvec3 dir;
    if (!dcam_ray(uv, dir)) { result[index] = dvec4(NAN64); return; }
    ivec2 t0 = pix - tile_origin + ivec2(1, 1);
    uint raw = texelFetch(ids, t0, 0).r;
    uint centre = raw & ID_MASK;
    bool large = raw > ID_MASK;
    double best = 1.0e300LF;
    bool found = false;
    if (centre != 0u) found = hit_triangle(centre - 1u, dir, best);
    // The triangles seen by the 8 neighbouring pixels: tested where the centre missed,
    // and, around a large centre triangle, where a neighbour shows another part of the
    // surface (a silhouette): there the rasterised straight edges may be off the true,
    // distorted edges by more than EDGE_SAG_PX (glmono/gl/passes.py), and the
    // neighbour's triangle may hide this ray. Elsewhere rasterisation put the pixel
    // centre in the right triangle (the view pass samples the distorted photo at the
    // pixel centres).
    // (Candidates are collected first and tested in loops: llvmpipe runs both sides of a
    // divergent `if` for every lane, but leaves a loop once no lane needs it.)
    ivec2 rc0 = cell_of(centre);
    uint first = centre;
    uint cand[8];
    int ncand = 0;
    // (a loop that no lane needs is skipped: a hit on a small triangle needs nothing)
    int nlook = (!found || large) ? 9 : 0;
    for (int i = 0; i < nlook; i++) {
        {
            int dx = i % 3 - 1, dy = i / 3 - 1;
            if (dx == 0 && dy == 0) continue;
            uint r = texelFetch(ids, t0 + ivec2(dx, dy), 0).r;
            uint id = r & ID_MASK;
            if (id == 0u || id == centre) continue;
            if (first == 0u) first = id;
            ivec2 d = abs(cell_of(id) - rc0);
            bool needed = !found || max(d.x, d.y) > 1;
            bool dup = false;
            for (int j = 0; j < ncand; j++) dup = dup || cand[j] == id;
            if (needed && !dup) cand[ncand++] = id;
        }
    }
    for (int i = 0; i < ncand; i++) found = hit_triangle(cand[i] - 1u, dir, best) || found;
    // nothing yet: the 3x3 block of cells around the first triangle seen (edge sag of
    // large triangles under strong distortion)
    int nblock = (!found && first != 0u) ? 18 : 0;
    ivec2 rcb = cell_of(first);
    for (int i = 0; i < nblock; i++) {
        int j = i >> 1;
        ivec2 n = rcb + ivec2(j - 3 * (j / 3) - 1, j / 3 - 1);
        if (n.x < 0 || n.y < 0 || n.x >= grid_cols - 1 || n.y >= grid_rows - 1) continue;
        found = hit_triangle(code_of(n, i & 1), dir, best) || found;
    }
    if (!found) { result[index] = dvec4(NAN64); return; }
    dvec3 hit = dcam_C + best * dir;
    dvec2 d = hit.xy - dcam_C.xy;
    result[index] = dvec4(hit.xy + world_origin.xy,
                          hit.z + dcam_curv * dot(d, d) + world_origin.z, best);
}
