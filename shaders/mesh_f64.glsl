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

// Moller-Trumbore in double of the ray C + t dir with the triangle of apparent vertices
// a, b, c; true (and best_t = t) when it hits at 0 < t < best_t (false at a NaN vertex).
bool triangle_hit(dvec3 a, dvec3 b, dvec3 c, dvec3 C, dvec3 dir, inout double best_t) {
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

bool mesh_outside(ivec2 rc) {
    return rc.x < 0 || rc.y < 0 || rc.x >= grid_cols - 1 || rc.y >= grid_rows - 1;
}

// triangle_hit with triangle `half_` of the block of centres (col, row) .. (col + 1,
// row + 1) (half 0: (r,c), (r+1,c), (r+1,c+1); half 1: (r,c), (r+1,c+1), (r,c+1)).
bool mesh_hit(ivec2 rc, int half_, dvec3 C, dvec3 dir, double curv, inout double best_t) {
    if (mesh_outside(rc)) return false;
    dvec3 a = mesh_vertex(rc, C, curv);
    dvec3 b = half_ == 0 ? mesh_vertex(rc + ivec2(0, 1), C, curv)
                         : mesh_vertex(rc + ivec2(1, 1), C, curv);
    dvec3 c = half_ == 0 ? mesh_vertex(rc + ivec2(1, 1), C, curv)
                         : mesh_vertex(rc + ivec2(1, 0), C, curv);
    return triangle_hit(a, b, c, C, dir, best_t);
}

// mesh_hit with both halves of cell rc (half 0 first, as two calls would), each vertex
// fetched once; nothing where the ray, whose lowest apparent height over the cell is
// zlo, passes above its four vertices by more than `margin`
// metres (a triangle lies within its vertices' heights: no hit is skipped).
bool mesh_cell_hit(ivec2 rc, dvec3 C, dvec3 dir, double curv, double zlo, double margin,
                    inout double best_t) {
    if (mesh_outside(rc)) return false;
    dvec3 v00 = mesh_vertex(rc, C, curv);
    dvec3 v10 = mesh_vertex(rc + ivec2(0, 1), C, curv);
    dvec3 v11 = mesh_vertex(rc + ivec2(1, 1), C, curv);
    dvec3 v01 = mesh_vertex(rc + ivec2(1, 0), C, curv);
    const double LOW = -1.0e300LF;
    double top = max(max(isnan(v00.z) ? LOW : v00.z, isnan(v10.z) ? LOW : v10.z),
                     max(isnan(v11.z) ? LOW : v11.z, isnan(v01.z) ? LOW : v01.z));
    if (zlo > top + margin) return false;
    bool found = triangle_hit(v00, v10, v11, C, dir, best_t);
    return triangle_hit(v00, v11, v01, C, dir, best_t) || found;
}
