// Exact per-pixel lookup: each photo pixel's true ray (double precision, distortion
// inverted exactly) is intersected with the triangles the view pass saw at and around
// that pixel; the nearest hit wins. Output per pixel: x, y, z (TRUE height), depth
// (z_cam, metres), relative to the local origin; depth = -1 where the ray hits nothing.

#include "camera_f64.glsl"

layout(local_size_x = 8, local_size_y = 8) in;

uniform usampler2D ids;        // view-pass ids of the tile, with a 1-pixel margin
uniform sampler2D heights;     // RG32F: height - origin z as hi + lo floats; NaN = hole
uniform dvec2 dgrid_origin;    // centre of cell (0, 0) relative to the local origin
uniform dvec2 dgrid_step;      // (dx, -dy)
uniform int grid_cols;
uniform int grid_rows;
uniform ivec2 tile_origin;     // photo pixel of ids texel (1, 1)
uniform ivec2 strip_origin;    // photo pixel of this dispatch's first output
uniform ivec2 strip_size;      // width, height of the output strip

uniform int point_count;       // > 0: look up the listed points instead of a pixel grid

layout(std430, binding = 0) buffer Out { dvec4 result[]; };
layout(std430, binding = 1) readonly buffer Points { dvec2 points[]; };  // (u, v) pixels

dvec3 vertex_at(ivec2 cr) {
    vec2 hl = texelFetch(heights, cr, 0).rg;
    double h = double(hl.x) + double(hl.y);
    dvec2 xy = dgrid_origin + dvec2(cr) * dgrid_step;
    dvec2 d = xy - dcam_C.xy;
    return dvec3(xy, h - dcam_curv * dot(d, d));   // apparent height
}

// Moller-Trumbore in double; t is the ray parameter (z_cam for our ray directions).
bool hit_triangle(uint id, dvec3 dir, inout double best_t) {
    int cell = int(id / 2u);
    int half_ = int(id) - 2 * cell;
    ivec2 rc = ivec2(cell % (grid_cols - 1), cell / (grid_cols - 1));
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
    if (!dcam_ray(uv, dir)) { result[index] = dvec4(0.0LF, 0.0LF, 0.0LF, -1.0LF); return; }
    ivec2 t0 = pix - tile_origin + ivec2(1, 1);
    uint centre = texelFetch(ids, t0, 0).r;
    double best = 1.0e300LF;
    bool found = false;
    if (centre != 0u) found = hit_triangle(centre - 1u, dir, best);
    // the triangles seen by the 8 neighbouring pixels (silhouettes, sub-pixel triangles)
    uint seen[9];
    seen[0] = centre;
    int nseen = 1;
    for (int dy = -1; dy <= 1; dy++) {
        for (int dx = -1; dx <= 1; dx++) {
            if (dx == 0 && dy == 0) continue;
            uint id = texelFetch(ids, t0 + ivec2(dx, dy), 0).r;
            bool dup = id == 0u;
            for (int k = 0; k < nseen; k++) dup = dup || seen[k] == id;
            if (dup) continue;
            seen[nseen++] = id;
            found = hit_triangle(id - 1u, dir, best) || found;
        }
    }
    // nothing yet: the 3x3 block of cells around the first triangle seen (edge sag of
    // large triangles under strong distortion)
    if (!found && (centre != 0u || nseen > 1)) {
        uint base = centre != 0u ? centre - 1u : seen[1] - 1u;
        int cell = int(base / 2u);
        ivec2 rc = ivec2(cell % (grid_cols - 1), cell / (grid_cols - 1));
        for (int dr = -1; dr <= 1; dr++) {
            for (int dc = -1; dc <= 1; dc++) {
                ivec2 n = rc + ivec2(dc, dr);
                if (n.x < 0 || n.y < 0 || n.x >= grid_cols - 1 || n.y >= grid_rows - 1) continue;
                uint id0 = uint(2 * (n.y * (grid_cols - 1) + n.x));
                found = hit_triangle(id0, dir, best) || found;
                found = hit_triangle(id0 + 1u, dir, best) || found;
            }
        }
    }
    if (!found) { result[index] = dvec4(0.0LF, 0.0LF, 0.0LF, -1.0LF); return; }
    dvec3 hit = dcam_C + best * dir;
    dvec2 d = hit.xy - dcam_C.xy;
    result[index] = dvec4(hit.xy, hit.z + dcam_curv * dot(d, d), best);
}
