// Exact first hits of arbitrary rays on the DEM mesh (double precision), for many
// cameras at once (the Monte Carlo of glmono/uncertainty.py): a 2-D walk over the DEM's
// cells along the ray's horizontal track, testing the two triangles of each cell
// (mesh_f64.glsl); blocks of 2^block_shift cells a side whose highest vertex lies below
// the ray over the whole block are skipped, and so are the triangles of a cell whose four
// vertices lie below it (mesh_cell_hit; 18 % less time on the Finse LUT's edge recast,
// the same bits). The first cell with a hit holds the nearest
// hit: the horizontal position moves monotonically with t and each triangle lies in
// its cell. Output per ray: world x, y, z (TRUE height), t; NaN where nothing is hit.

#include "mesh_f64.glsl"

layout(local_size_x = 64) in;

uniform sampler2D block_max;   // R32F (blocks): highest true height - origin z, -inf = none
uniform int block_shift;       // log2 of the block side in cells
uniform double curv;           // curvature coefficient c (z' = z - c D^2)
uniform dvec3 world_origin;
uniform int ray_count;

layout(std430, binding = 0) buffer Out { dvec4 result[]; };
// per ray two dvec4: origin (xyz relative to the scene origin), direction (xyz)
layout(std430, binding = 1) readonly buffer Rays { dvec4 rays[]; };

const double NAN64 = packDouble2x32(uvec2(0u, 0x7FF80000u));
const double BIG = 1.0e300LF;

// t at which f0 + t fd reaches the next integer multiple of `unit` along one axis
double next_boundary(double f0, double fd, double pos, double unit) {
    if (fd > 0.0LF) return ((floor(pos / unit) + 1.0LF) * unit - f0) / fd;
    if (fd < 0.0LF) return ((ceil(pos / unit) - 1.0LF) * unit - f0) / fd;
    return BIG;
}

void main() {
    int i = int(gl_GlobalInvocationID.x);
    if (i >= ray_count) return;
    dvec3 C = rays[2 * i].xyz, dir = rays[2 * i + 1].xyz;
    result[i] = dvec4(NAN64);
    if (isnan(C.x) || isnan(dir.x)) return;
    // the track in fractional cell coordinates: f(t) = f0 + t fd; cells [0, cols-1)
    dvec2 f0 = (C.xy - dgrid_origin) / dgrid_step;
    dvec2 fd = dir.xy / dgrid_step;
    dvec2 lim = dvec2(grid_cols - 1, grid_rows - 1);
    double t0 = 0.0LF, t1 = BIG;
    for (int a = 0; a < 2; a++) {       // clip the track to the grid (slabs)
        if (fd[a] == 0.0LF) {
            if (f0[a] < 0.0LF || f0[a] > lim[a]) t1 = -1.0LF;
        } else {
            double ta = (0.0LF - f0[a]) / fd[a], tb = (lim[a] - f0[a]) / fd[a];
            t0 = max(t0, min(ta, tb));
            t1 = min(t1, max(ta, tb));
        }
    }
    double margin = 1.0e-3LF
        + 1.0e-8LF * abs(dir.z) / max(max(abs(fd.x), abs(fd.y)), 1.0e-300LF);
    double unit = double(1 << block_shift);
    ivec2 nblocks = textureSize(block_max, 0);
    double best = BIG;
    bool found = false;
    double t = t0;
    int steps = 4 * (grid_cols + grid_rows) + 16;   // a track crosses fewer cells
    for (int k = 0; k < steps && t < t1 && !found; k++) {
        double tn = t + 1.0e-7LF * max(1.0LF, abs(t));   // just inside the next cell
        dvec2 pos = clamp(f0 + tn * fd, dvec2(0.0LF), lim - 1.0e-9LF);
        ivec2 cell = ivec2(floor(pos));
        ivec2 blk = min(cell >> block_shift, nblocks - 1);
        double t_cell = min(next_boundary(f0.x, fd.x, pos.x, 1.0LF),
                            next_boundary(f0.y, fd.y, pos.y, 1.0LF));
        double t_blk = min(next_boundary(f0.x, fd.x, pos.x, unit),
                           next_boundary(f0.y, fd.y, pos.y, unit));
        double t_end = min(t_blk, t1);
        double zlo = min(C.z + t * dir.z, C.z + t_end * dir.z);
        double top = double(texelFetch(block_max, blk, 0).r);
        if (zlo > top) {            // the ray passes above the whole block
            t = max(t_blk, tn);
            continue;
        }
        // the ray's lowest point over the cell, and how far a hit that mesh_hit accepts
        // (1e-9 of an edge past it) may lie below that: the cell is skipped above both
        double z_cell = min(C.z + t * dir.z, C.z + min(t_cell, t1) * dir.z);
        found = mesh_cell_hit(cell, C, dir, curv, z_cell, margin, best);
        t = max(t_cell, tn);
    }
    if (!found) return;
    dvec3 hit = C + best * dir;
    dvec2 d = hit.xy - C.xy;
    result[i] = dvec4(hit.xy + world_origin.xy, hit.z + curv * dot(d, d) + world_origin.z,
                      best);
}
