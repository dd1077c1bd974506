// Top-down pass: an orthographic render of the DEM mesh over an output grid (north up,
// texel row 0 = the tile's top row). Each cell's world point (the exact mesh point at
// its centre, relative to the local origin) is projected into the photo
// with the full camera model (camera.glsl: distortion and curvature), tested against the
// view pass's depth map and textured from the photo.
//
// No mesh is rasterised: one triangle covers the tile and each fragment computes the
// exact mesh points at its cell centres from the four heights around it (rasterising the
// DEM's triangles top-down gives the same points and costs far more on llvmpipe).
// llvmpipe runs every fragment through every instruction (both sides of branches, and
// on after a discard), so the pass's speed is its instruction count: the affine maps
// from the cell index are precomputed (glmono/gl/topdown.py), there are no divisions
// by uniforms, and choices fixed for a pass are compile-time variants.
//
// Compile-time variants: RESAMPLING (0 nearest, 1 bilinear, 2 area: mipmaps + gradients),
// BANDS (0 to 4: the photo's bands, 0 = visibility alone), QUALITY (1: the quality
// targets), PHOTO_TILED (1: the photo is split into several textures, see own_rect) and
// MAX_DIST (1: a horizontal distance limit), CLEARANCE (1: the camera's clearance,
// camera.glsl's cam_cleared: points on triangles with a vertex inside it are no DEM);
// NOT_OWNED (a constant from
// glmono/gl/topdown.py): what a cell that another photo tile owns writes (the targets
// blend by MAX and are cleared to it; 8-bit ones clamp it to 0).
// Outputs: one target per band and per quantity, each texel holding PACK = 4 cells of a
// row in its 4 channels, so that a target's bytes are those of a single-band (w, h)
// image and read back straight into band-planar arrays (shading 4 cells per fragment
// roughly halves llvmpipe's cost per cell: its per-fragment work is shared).
// band[0 .. BANDS-1] = the photo sample where seen, else 0; seen = 1/255 where seen,
// else 0 (an 8-bit target reads back as bytes 0/1: a bool array); QUALITY: q_dist =
// distance to the camera in metres, q_angle = incidence angle in degrees from the
// surface normal, q_ground = ground size of a photo pixel in metres; all 0 without DEM.
//
// A cell is addressed by cellc = (col, row) + 0.5 in the output grid: exact in float,
// and independent of the tile, so that tiles have no seams.

#define PACK 4

#include "camera.glsl"

uniform sampler2D heights;     // RG32F (cols x rows): height - origin z in .r; NaN = hole
uniform vec2 heights_inv_size; // 1 / (cols, rows)
uniform int grid_cols;
uniform int grid_rows;
uniform vec2 grid_step;        // DEM cell step (dx, -dy), metres
uniform vec4 cell_to_grid;     // fractional DEM (col, row) of a cell: cellc * .xy + .zw
uniform vec4 cell_to_d;        // cell centre xy - camera xy, metres: cellc * .xy + .zw
uniform vec2 out_res;          // output cell size (x, y), metres, both positive
uniform ivec2 tile_offset;     // (col, row) of the tile's top-left cell in the output grid

#if defined VERTEX_SHADER
// one triangle covering the tile: every PACK cells of a row get exactly one fragment
// (drawn once per scissor rectangle: the bins that may hold a seen cell, glmono/frustum.py)
void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
#endif

#if defined FRAGMENT_SHADER
// The mesh point at fractional DEM (col, row) f (the triangles of glmono/terrain.py, the
// same formula as Terrain.height_at): z relative to the origin; false outside the mesh
// or in a hole. Outside, z continues the nearest block's plane, so that screen-space
// derivatives stay smooth at the DEM's edge. normal: the triangle's unit normal.
// d: the point's horizontal offset from the camera (for the clearance).
bool surface_at(vec2 f, vec2 d, out float z, out vec3 normal) {
    ivec2 rc = clamp(ivec2(floor(f)), ivec2(0), ivec2(grid_cols - 2, grid_rows - 2));
    vec2 rcf = vec2(rc);
    vec2 ab = f - rcf;                                   // a east, b south in the block
    // the four heights in one gather (the 2x2 texels around the corner they share):
    // .w = (c, r), .z = (c + 1, r), .x = (c, r + 1), .y = (c + 1, r + 1)
    vec4 g = textureGather(heights, (rcf + 1.0) * heights_inv_size, 0);
    float z00 = g.w, z01 = g.z, z10 = g.x, z11 = g.y;
    bool lower = ab.y >= ab.x;                           // half 0: (r,c), (r+1,c), (r+1,c+1)
    float za = lower ? z11 - z10 : z01 - z00;            // dz per column step
    float zb = lower ? z10 - z00 : z11 - z01;            // dz per row step (south)
    z = z00 + ab.x * za + ab.y * zb;
    normal = normalize(vec3(-za / grid_step.x, -zb / grid_step.y, 1.0));
    bool inside = f.x >= 0.0 && f.y >= 0.0 && f.x <= float(grid_cols - 1)
                  && f.y <= float(grid_rows - 1);
#if CLEARANCE
    // the triangle's vertices, relative to the camera: (r,c), (r+1,c+1), and (r+1,c) or
    // (r,c+1) by the half
    vec2 v00 = d - ab * grid_step, v11 = v00 + grid_step;
    vec2 v3 = v00 + (lower ? vec2(0.0, grid_step.y) : vec2(grid_step.x, 0.0));
    float r2 = cam_clearance * cam_clearance;
    inside = inside && dot(v00, v00) >= r2 && dot(v11, v11) >= r2 && dot(v3, v3) >= r2;
#endif
    return inside && !isnan(z);
}

uniform sampler2D depth_map;   // depth texture of depth_tile: z_cam / far_m, 1 = nothing
uniform vec4 depth_st;         // photo pixel (i, j) -> gather coordinates of the 2x2
                               // texels from it: (i, j) * .xy + .zw
uniform float far_m;
uniform sampler2D photo;       // photo texture of photo_tile (normalized or float), mipmapped
uniform vec4 photo_st;         // photo position uv -> texture coordinates: uv * .xy + .zw
uniform vec2 photo_size;       // W, H
// the photo texture holds photo pixels photo_tile.xy .. photo_tile.xy + photo_tile.zw - 1
uniform ivec4 photo_tile;
#if PHOTO_TILED
// photo tiling (photos past the GL size limit, or a memory budget): this pass writes only
// the points that project into own_rect (u_lo, v_lo, u_hi, v_hi: lo <= uv < hi), plus,
// when own_outside, those outside the frame or behind the camera
uniform vec4 own_rect;
uniform bool own_outside;
#endif
#if MAX_DIST
uniform float max_dist;        // horizontal distance limit in metres
#endif
uniform vec2 vis_tol;          // visibility tolerance: metres + fraction of z_cam

// the fragment at target texel (x, row) shades cells PACK * x + k of the row, k < PACK,
// into channel k
#if BANDS > 0
layout(location = 0) out vec4 band[BANDS];   // locations 0 .. BANDS - 1
#endif
layout(location = BANDS) out vec4 seen_out;
#if QUALITY
layout(location = BANDS + 1) out vec4 q_dist;
layout(location = BANDS + 2) out vec4 q_angle;
layout(location = BANDS + 3) out vec4 q_ground;
#endif

void main() {
    // the row's first cell of this fragment
    vec2 cell0 = vec2(tile_offset) + vec2(floor(gl_FragCoord.x) * float(PACK) + 0.5,
                                          gl_FragCoord.y);
    vec2 d[PACK];       // horizontal, from the camera
    float z[PACK];
    vec3 v_normal[PACK];
    bool on_dem[PACK], in_model[PACK];
    vec3 pc[PACK];
    vec2 uv[PACK];
    for (int k = 0; k < PACK; k++) {
        vec2 cellc = cell0 + vec2(float(k), 0.0);
        d[k] = cellc * cell_to_d.xy + cell_to_d.zw;
        on_dem[k] = surface_at(cellc * cell_to_grid.xy + cell_to_grid.zw, d[k], z[k],
                               v_normal[k]);
        // camera frame (curvature: the apparent height, camera.glsl's cam_apparent)
        pc[k] = cam_R * vec3(d[k], z[k] - cam_curv * dot(d[k], d[k]) - cam_C.z);
        uv[k] = cam_image_exact(pc[k], in_model[k]);
    }
    for (int k = 0; k < PACK; k++) {
        vec2 st = uv[k] * photo_st.xy + photo_st.zw;     // in the photo texture
#if RESAMPLING == 2 || QUALITY
        // photo pixels per output cell: along the row the difference over the cell's
        // pair (k, k ^ 1) (the 2x2 quads' dFdx), across rows dFdy (uniform control flow)
        int k0 = k & ~1;
        vec2 uv_dx = uv[k0 + 1] - uv[k0], uv_dy = dFdy(uv[k]);
        vec2 st_dx = uv_dx * photo_st.xy, st_dy = uv_dy * photo_st.xy;
#endif
        bool inframe = in_model[k] && uv[k].x >= -0.5 && uv[k].y >= -0.5
                       && uv[k].x <= photo_size.x - 0.5 && uv[k].y <= photo_size.y - 0.5;
        // Reference depth: the nearest pixel's, or the bilinear one when larger (smooth
        // surfaces at grazing angles). A nearest pixel that sees no terrain has nothing
        // in front of the point (it lies on a skyline or in a sub-pixel sliver): seen.
        // The 2x2 pixels come in one gather (.w = (i, j), .z = (i + 1, j), .x = (i, j +
        // 1), .y = (i + 1, j + 1)); the depth texture holds the fragment's own photo tile
        // and a margin around it, which covers them for every cell that is kept.
        vec2 i0 = floor(uv[k]);
        vec2 fr = uv[k] - i0;
        vec4 g = textureGather(depth_map, i0 * depth_st.xy + depth_st.zw, 0);
        vec4 dq = mix(vec4(-1.0), g * far_m, lessThan(g, vec4(1.0)));   // -1: no terrain
        float d00 = dq.w, d10 = dq.z, d01 = dq.x, d11 = dq.y;
        float ref = fr.y < 0.5 ? (fr.x < 0.5 ? d00 : d10) : (fr.x < 0.5 ? d01 : d11);
        bool skyline = min(min(d00, d10), min(d01, d11)) < 0.0;  // no sky blended in
        if (!skyline) ref = max(ref, mix(mix(d00, d10, fr.x), mix(d01, d11, fr.x), fr.y));
        float zc = pc[k].z;
        bool seen = inframe && on_dem[k]
                    && (ref < 0.0 || zc <= ref + vis_tol.x + vis_tol.y * zc);
#if MAX_DIST
        seen = seen && dot(d[k], d[k]) <= max_dist * max_dist;
#endif
        // one texture read per cell; at skylines the nearest texel (read at its centre,
        // where the linear filter returns it exactly), so no sky is blended in
        vec2 st_q = floor(uv[k] + 0.5) * photo_st.xy + photo_st.zw;
#if RESAMPLING == 0
        ivec2 q = clamp(ivec2(floor(uv[k] + 0.5)), ivec2(0), ivec2(photo_size) - 1);
        vec4 c = texelFetch(photo, clamp(q - photo_tile.xy, ivec2(0), photo_tile.zw - 1), 0);
#elif RESAMPLING == 1
        // (the sampler clamps to the texture: the frame's edges need no clamps here)
        vec4 c = textureLod(photo, skyline ? st_q : st, 0.0);
#else
        // a cell behind the camera has no footprint: level 0
        bool flat_ = skyline || any(isnan(vec4(st_dx, st_dy)))
                     || any(isinf(vec4(st_dx, st_dy)));
        vec4 c = textureGrad(photo, skyline ? st_q : st,
                             flat_ ? vec2(0.0) : st_dx, flat_ ? vec2(0.0) : st_dy);
#endif
        c = seen ? c : vec4(0.0);
        float s = seen ? 1.0 / 255.0 : 0.0;
#if QUALITY
        float px_per_cell = abs(uv_dx.x * uv_dy.y - uv_dx.y * uv_dy.x);
        vec3 ray = vec3(d[k], z[k] - cam_C.z);
        float dist = length(ray);
        float cosi = clamp(dot(-ray / dist, v_normal[k]), -1.0, 1.0);
        float ground = px_per_cell > 0.0 && !isinf(px_per_cell)
                       ? sqrt(out_res.x * out_res.y / px_per_cell) : 0.0;
        vec3 info = on_dem[k] ? vec3(dist, degrees(acos(cosi)), ground) : vec3(0.0);
#endif
#if PHOTO_TILED
        // photo tiling: only the cells that project into own_rect (and, when
        // own_outside, those outside the frame or behind the camera) are this pass's
        bool owned = inframe ? all(greaterThanEqual(uv[k], own_rect.xy))
                               && all(lessThan(uv[k], own_rect.zw))
                             : own_outside;
        c = owned ? c : vec4(NOT_OWNED);
        s = owned ? s : NOT_OWNED;
#if QUALITY
        info = owned ? info : vec3(NOT_OWNED);
#endif
#endif
#if BANDS > 0
        for (int i = 0; i < BANDS; i++) band[i][k] = c[i];
#endif
        seen_out[k] = s;
#if QUALITY
        q_dist[k] = info.x;
        q_angle[k] = info.y;
        q_ground[k] = info.z;
#endif
    }
}
#endif
