// Exact per-pixel lookup: each photo pixel's true ray (double precision, distortion
// inverted exactly) is intersected with the triangles the view pass saw at and around
// that pixel; the nearest hit wins. Output per pixel: world x, y, z (TRUE height) and
// depth (z_cam, metres) in double precision; NaN where the ray hits nothing.

#include "camera_f64.glsl"

layout(local_size_x = 8, local_size_y = 8) in;

const uint ID_MASK = 0x7FFFFFFFu;  // view-pass ids: bit 31 flags large triangles

uniform usampler2D ids;        // view-pass ids of the tile, with a 1-pixel margin
uniform sampler2D heights;     // RG32F: height - origin z as hi + lo floats; NaN = hole
uniform dvec2 dgrid_origin;    // centre of cell (0, 0) relative to the local origin
uniform dvec2 dgrid_step;      // (dx, -dy)
uniform int grid_cols;
uniform int grid_rows;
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

dvec3 vertex_at(ivec2 cr) {
    vec2 hl = texelFetch(heights, cr, 0).rg;
    double h = double(hl.x) + double(hl.y);
    dvec2 xy = dgrid_origin + dvec2(cr) * dgrid_step;
    dvec2 d = xy - dcam_C.xy;
    return dvec3(xy, h - dcam_curv * dot(d, d));   // apparent height
}

// Moller-Trumbore in double; t is the ray parameter (z_cam for our ray directions).
// code: the view-pass triangle code (row << 16 | col << 1 | half).
bool hit_triangle(uint code, dvec3 dir, inout double best_t) {
    int half_ = int(code & 1u);
    ivec2 rc = ivec2(int((code >> 1) & 0x7FFFu), int(code >> 16));
    if (rc.x < 0 || rc.y < 0 || rc.x >= grid_cols - 1 || rc.y >= grid_rows - 1) return false;
    dvec3 a = vertex_at(rc);
    dvec3 b = half_ == 0 ? vertex_at(rc + ivec2(0, 1)) : vertex_at(rc + ivec2(1, 1));
    dvec3 c = half_ == 0 ? vertex_at(rc + ivec2(1, 1)) : vertex_at(rc + ivec2(1, 0));
    if (isnan(a.z) || isnan(b.z) || isnan(c.z)) return false;
    dvec3 e1 = b - a, e2 = c - a;
    dvec3 p = cross(dir, e2);
    double det = dot(e1, p);
    if (abs(det) < 1.0e-300LF) return false;
    double inv = 1.0LF / det;
    dvec3 s = dcam_C - a;
    double bu = dot(s, p) * inv;
    const double EPS = 1.0e-9LF;
    if (bu < -EPS || bu > 1.0LF + EPS) return false;
    dvec3 q = cross(s, e1);
    double bv = dot(dir, q) * inv;
    if (bv < -EPS || bu + bv > 1.0LF + EPS) return false;
    double t = dot(e2, q) * inv;
    if (t <= 0.0LF || t >= best_t) return false;
    best_t = t;
    return true;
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
