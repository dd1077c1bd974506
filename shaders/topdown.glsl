// Top-down pass: an orthographic render of the DEM mesh over an output grid (north up,
// texel row 0 = the tile's top row). Each fragment's world point (the exact mesh point
// at the output cell centre, relative to the local origin) is projected into the photo
// with the full camera model (camera.glsl: distortion and curvature), tested against the
// view pass's depth map and textured from the photo.
//
// Modes: triangles (vertex k = corner k % 3 of triangle k / 3, the grid numbering of
// glmono/terrain.py) or points (vertex k = cell centre k; used on the DEM's own grid,
// where output cell centres are the mesh vertices).
//
// Outputs: color = photo sample (0 where not seen); info = (seen 0/1, distance to the
// camera in metres, incidence angle in degrees from the surface normal, ground size of a
// photo pixel in metres). Cells without DEM get no fragment (cleared to 0).

#include "camera.glsl"

uniform sampler2D heights;     // R32F (cols x rows): height - origin z; NaN = hole
uniform vec2 grid_origin;      // centre of DEM cell (0, 0) relative to the local origin
uniform vec2 grid_step;        // (dx, -dy)
uniform int grid_cols;
uniform int grid_rows;
uniform vec2 out_origin;       // output grid: (left, top) edges relative to the origin
uniform vec2 out_res;          // output cell size (x, y), metres, both positive
uniform ivec2 tile_offset;     // (col, row) of the tile's top-left cell in the output grid
uniform ivec2 tile_size;       // tile (width, height) in cells
uniform bool points_mode;

#if defined VERTEX_SHADER
flat out vec3 v_plane;   // z at the anchor, dz per column step, dz per row step (south)
flat out vec2 v_anchor;  // xy of the anchor vertex (the block's (r, c) corner)
flat out vec3 v_normal;  // unit surface normal (true heights)

const ivec2 CORNERS[6] = ivec2[6](ivec2(0, 0), ivec2(0, 1), ivec2(1, 1),   // half 0
                                  ivec2(0, 0), ivec2(1, 1), ivec2(1, 0));  // half 1
                                  // (column offset, row offset)
float h_at(ivec2 cr) { return texelFetch(heights, cr, 0).r; }

void main() {
    ivec2 cr;
    bool hole;
    if (points_mode) {
        cr = ivec2(gl_VertexID % grid_cols, gl_VertexID / grid_cols);
        float z = h_at(cr);
        hole = isnan(z);
        v_plane = vec3(z, 0.0, 0.0);
        v_anchor = grid_origin + vec2(cr) * grid_step;
        v_normal = vec3(0.0, 0.0, 1.0);
        gl_PointSize = 1.0;
    } else {
        int tri = gl_VertexID / 3;
        int corner = gl_VertexID - 3 * tri;
        int cell = tri / 2;
        int half_ = tri - 2 * cell;
        ivec2 rc = ivec2(cell % (grid_cols - 1), cell / (grid_cols - 1));  // (col, row)
        float z00 = h_at(rc);
        float z01 = h_at(rc + ivec2(1, 0));
        float z10 = h_at(rc + ivec2(0, 1));
        float z11 = h_at(rc + ivec2(1, 1));
        // the same interpolation as Terrain.height_at: a east, b south within the block
        float za, zb;
        if (half_ == 0) { za = z11 - z10; zb = z10 - z00; hole = isnan(z10); }
        else            { za = z01 - z00; zb = z11 - z01; hole = isnan(z01); }
        hole = hole || isnan(z00) || isnan(z11);
        v_plane = vec3(z00, za, zb);
        v_anchor = grid_origin + vec2(rc) * grid_step;
        // z = z00 + za (x - ax) / dx + zb (ay - y) / dy
        v_normal = normalize(vec3(-za / grid_step.x, -zb / grid_step.y, 1.0));
        cr = rc + CORNERS[3 * half_ + corner];
    }
    vec2 xy = grid_origin + vec2(cr) * grid_step;
    if (!points_mode) {
        // push the mesh's outer boundary out by a hair so output cell centres lying
        // exactly on it (the DEM's own grid) are rasterised
        float e = 1.0e-3;
        if (cr.x == 0) xy.x -= e * grid_step.x;
        if (cr.x == grid_cols - 1) xy.x += e * grid_step.x;
        if (cr.y == 0) xy.y -= e * grid_step.y;
        if (cr.y == grid_rows - 1) xy.y += e * grid_step.y;
    }
    vec2 tile_left_top = out_origin + vec2(tile_offset) * vec2(out_res.x, -out_res.y);
    vec2 span = vec2(tile_size) * out_res;
    vec2 ndc = vec2(2.0 * (xy.x - tile_left_top.x) / span.x - 1.0,
                    2.0 * (tile_left_top.y - xy.y) / span.y - 1.0);   // row 0 = top
    gl_Position = hole ? vec4(2.0, 2.0, 2.0, 1.0) : vec4(ndc, 0.0, 1.0);
}
#endif

#if defined FRAGMENT_SHADER
flat in vec3 v_plane;
flat in vec2 v_anchor;
flat in vec3 v_normal;

uniform sampler2D depth_map;   // depth texture of photo_tile: z_cam / far_m, 1 = nothing
uniform float far_m;
uniform sampler2D photo;       // photo texture of photo_tile (normalized or float), mipmapped
uniform vec2 photo_size;       // W, H
// photo tiling (photos past the GL size limit, or a memory budget): the depth and photo
// textures hold photo pixels photo_tile.xy .. photo_tile.xy + photo_tile.zw - 1; this pass
// writes only the points that project into own_rect (u_lo, v_lo, u_hi, v_hi: lo <= uv <
// hi), plus, when own_outside, those outside the frame or behind the camera
uniform ivec4 photo_tile;
uniform vec4 own_rect;
uniform bool own_outside;
uniform int resampling;        // 0 nearest, 1 bilinear, 2 area (mipmaps + gradients)
uniform float max_dist;        // horizontal distance limit in metres (<= 0: none)
uniform vec2 vis_tol;          // visibility tolerance: metres + fraction of z_cam

layout(location = 0) out vec4 color;
layout(location = 1) out vec4 info;

float depth_at(ivec2 p) {
    ivec2 wh = ivec2(photo_size);
    if (p.x < 0 || p.y < 0 || p.x >= wh.x || p.y >= wh.y) return -1.0;
    ivec2 q = clamp(p - photo_tile.xy, ivec2(0), photo_tile.zw - 1);
    float d = texelFetch(depth_map, q, 0).r;
    return d < 1.0 ? d * far_m : -1.0;   // -1 = the pixel sees no terrain
}

void main() {
    ivec2 cell = tile_offset + ivec2(gl_FragCoord.xy);
    vec2 xy = out_origin + (vec2(cell) + 0.5) * vec2(out_res.x, -out_res.y);
    float z = v_plane.x + (xy.x - v_anchor.x) / grid_step.x * v_plane.y
              + (xy.y - v_anchor.y) / grid_step.y * v_plane.z;
    vec3 p = vec3(xy, z);
    vec3 pc = cam_R * (cam_apparent(p) - cam_C);
    vec3 h = cam_image_h(pc);
    vec2 uv = h.xy / h.z;
    vec2 st = (uv - vec2(photo_tile.xy) + 0.5) / vec2(photo_tile.zw);
    // derivatives in uniform control flow: photo pixels per output cell
    vec2 st_dx = dFdx(st), st_dy = dFdy(st);
    vec2 du = dFdx(uv), dv = dFdy(uv);
    float px_per_cell = abs(du.x * dv.y - du.y * dv.x);

    bool front = pc.z > 0.0;
    bool inframe = front && uv.x >= -0.5 && uv.y >= -0.5 && uv.x <= photo_size.x - 0.5
                   && uv.y <= photo_size.y - 0.5;
    vec2 dxy = p.xy - cam_C.xy;
    bool near_enough = max_dist <= 0.0 || dot(dxy, dxy) <= max_dist * max_dist;
    bool seen = false;
    bool skyline = false;   // a 2x2 neighbour sees no terrain: do not blend the sky in
    if (inframe && near_enough) {
        // reference depth: the nearest pixel's, or the bilinear one when larger (smooth
        // surfaces at grazing angles). A nearest pixel that sees no terrain has nothing
        // in front of the point (it lies on a skyline or in a sub-pixel sliver): seen.
        ivec2 i0 = ivec2(floor(uv));
        vec2 fr = uv - vec2(i0);
        float d00 = depth_at(i0), d10 = depth_at(i0 + ivec2(1, 0));
        float d01 = depth_at(i0 + ivec2(0, 1)), d11 = depth_at(i0 + ivec2(1, 1));
        float ref = depth_at(ivec2(floor(uv + 0.5)));
        if (min(min(d00, d10), min(d01, d11)) >= 0.0) {
            ref = max(ref, mix(mix(d00, d10, fr.x), mix(d01, d11, fr.x), fr.y));
        } else {
            skyline = true;
        }
        seen = ref < 0.0 || pc.z <= ref + vis_tol.x + vis_tol.y * pc.z;
    }
    vec4 c = vec4(0.0);
    if (seen) {
        if (resampling == 0 || skyline) {
            ivec2 q = clamp(ivec2(floor(uv + 0.5)), ivec2(0), ivec2(photo_size) - 1);
            c = texelFetch(photo, clamp(q - photo_tile.xy, ivec2(0), photo_tile.zw - 1), 0);
        } else if (resampling == 1) {
            c = textureLod(photo, st, 0.0);
        } else if (any(isnan(vec4(st_dx, st_dy))) || any(isinf(vec4(st_dx, st_dy)))) {
            // a helper fragment of the quad fell behind the camera: no footprint
            c = textureLod(photo, st, 0.0);
        } else {
            c = textureGrad(photo, st, st_dx, st_dy);
        }
    }
    vec3 ray = p - vec3(cam_C.xy, cam_C.z);
    float dist = length(ray);
    float cosi = clamp(dot(-ray / dist, v_normal), -1.0, 1.0);
    float ground = px_per_cell > 0.0 && !isinf(px_per_cell) ? sqrt(out_res.x * out_res.y / px_per_cell) : 0.0;
    bool owned = inframe ? all(greaterThanEqual(uv, own_rect.xy)) && all(lessThan(uv, own_rect.zw))
                         : own_outside;
    if (!owned) discard;
    color = c;
    info = vec4(seen ? 1.0 : 0.0, dist, degrees(acos(cosi)), ground);
}
#endif
