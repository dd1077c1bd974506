// The DEM mesh in double precision (glmono/terrain.py's triangles), for exact ray hits.
// Included by refine.glsl and raycast.glsl. Coordinates relative to the scene's origin.

uniform sampler2D heights;     // RG32F: height - origin z as hi + lo floats; NaN = hole
uniform dvec2 dgrid_origin;    // centre of cell (0, 0) relative to the local origin
uniform dvec2 dgrid_step;      // (dx, -dy)
uniform int grid_cols;
uniform int grid_rows;
uniform double mesh_clearance; // the camera's clearance (camera.glsl's cam_cleared), metres

const double MESH_NAN = packDouble2x32(uvec2(0u, 0x7FF80000u));

// The vertex at grid centre (col, row) with its APPARENT height seen from C (curvature
// and refraction: z - curv * D^2, D the horizontal distance to C); NaN height (a hole)
// closer than mesh_clearance to C horizontally (the camera's own ground).
dvec3 mesh_vertex(ivec2 cr, dvec3 C, double curv) {
    vec2 hl = texelFetch(heights, cr, 0).rg;
    double h = double(hl.x) + double(hl.y);
    dvec2 xy = dgrid_origin + dvec2(cr) * dgrid_step;
    dvec2 d = xy - C.xy;
    double d2 = dot(d, d);
    return dvec3(xy, d2 < mesh_clearance * mesh_clearance ? MESH_NAN : h - curv * d2);
}

// Moller-Trumbore in double of the ray C + t dir with triangle `half_` of the block of
// centres (col, row) .. (col + 1, row + 1) (half 0: (r,c), (r+1,c), (r+1,c+1); half 1:
// (r,c), (r+1,c+1), (r,c+1)); true (and best_t = t) when it hits at 0 < t < best_t.
bool mesh_hit(ivec2 rc, int half_, dvec3 C, dvec3 dir, double curv, inout double best_t) {
    if (rc.x < 0 || rc.y < 0 || rc.x >= grid_cols - 1 || rc.y >= grid_rows - 1) return false;
    dvec3 a = mesh_vertex(rc, C, curv);
    dvec3 b = half_ == 0 ? mesh_vertex(rc + ivec2(0, 1), C, curv)
                         : mesh_vertex(rc + ivec2(1, 1), C, curv);
    dvec3 c = half_ == 0 ? mesh_vertex(rc + ivec2(1, 1), C, curv)
                         : mesh_vertex(rc + ivec2(1, 0), C, curv);
    if (isnan(a.z) || isnan(b.z) || isnan(c.z)) return false;
    dvec3 e1 = b - a, e2 = c - a;
    dvec3 p = cross(dir, e2);
    double det = dot(e1, p);
    if (abs(det) < 1.0e-300LF) return false;
    double inv = 1.0LF / det;
    dvec3 s = C - a;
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
