// Top-down pass: an orthographic render of the DEM mesh over an output grid (north up,
// texel row 0 = the tile's top row). Each fragment's world point (the exact mesh point
// at the output cell centre, relative to the local origin) is projected into the photo
// with the full camera model (camera.glsl: distortion and curvature), tested against the
// view pass's depth map and textured from the photo.
//
// No mesh is rasterised: one triangle covers the tile and each fragment computes the
// exact mesh point at its cell centre from the four heights around it (rasterising the
// DEM's triangles top-down gives the same points and costs far more on llvmpipe).
//
// Compile-time variants: RESAMPLING (0 nearest, 1 bilinear, 2 area: mipmaps + gradients)
// and QUALITY (1: fill info.yzw).
// Outputs: color = photo sample, alpha = seen (times the photo's own alpha); info =
// (seen 0/1, distance to the camera in metres, incidence angle in degrees from the
// surface normal, ground size of a photo pixel in metres); all 0 where there is no DEM.

#include "camera.glsl"

uniform sampler2D heights;     // RG32F (cols x rows): height - origin z in .r; NaN = hole
uniform vec2 grid_origin;      // centre of DEM cell (0, 0) relative to the local origin
uniform vec2 grid_step;        // (dx, -dy)
uniform int grid_cols;
uniform int grid_rows;
uniform vec2 out_origin;       // output grid: (left, top) edges relative to the origin
uniform vec2 out_res;          // output cell size (x, y), metres, both positive
uniform ivec2 tile_offset;     // (col, row) of the tile's top-left cell in the output grid

#if defined VERTEX_SHADER
// one triangle covering the whole tile: every output cell gets exactly one fragment
void main() {
    vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));
    gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);
}
#endif

#if defined FRAGMENT_SHADER
float h_at(ivec2 cr) { return texelFetch(heights, cr, 0).r; }

// The mesh point at world xy (the triangles of glmono/terrain.py, the same formula as
// Terrain.height_at): false outside the mesh or in a hole. Outside, z continues the
// nearest block's plane, so that screen-space derivatives stay smooth at the DEM's edge.
// normal: the triangle's unit normal.
bool surface_at(vec2 xy, out float z, out vec3 normal) {
    vec2 f = (xy - grid_origin) / grid_step;            // fractional (col, row) of centres
    ivec2 rc = clamp(ivec2(floor(f)), ivec2(0), ivec2(grid_cols - 2, grid_rows - 2));
    vec2 ab = f - vec2(rc);                              // a east, b south in the block
    float z00 = h_at(rc), z01 = h_at(rc + ivec2(1, 0));
    float z10 = h_at(rc + ivec2(0, 1)), z11 = h_at(rc + ivec2(1, 1));
    bool lower = ab.y >= ab.x;                           // half 0: (r,c), (r+1,c), (r+1,c+1)
    float za = lower ? z11 - z10 : z01 - z00;            // dz per column step
    float zb = lower ? z10 - z00 : z11 - z01;            // dz per row step (south)
    z = z00 + ab.x * za + ab.y * zb;
    normal = normalize(vec3(-za / grid_step.x, -zb / grid_step.y, 1.0));
    bool inside = f.x >= 0.0 && f.y >= 0.0 && f.x <= float(grid_cols - 1)
                  && f.y <= float(grid_rows - 1);
    return inside && !isnan(z);
}

uniform sampler2D depth_map;   // depth texture of depth_tile: z_cam / far_m, 1 = nothing
uniform float far_m;
uniform sampler2D photo;       // photo texture of photo_tile (normalized or float), mipmapped
uniform vec2 photo_size;       // W, H
// photo tiling (photos past the GL size limit, or a memory budget): the photo texture
// holds photo pixels photo_tile.xy .. photo_tile.xy + photo_tile.zw - 1; this pass
// writes only the points that project into own_rect (u_lo, v_lo, u_hi, v_hi: lo <= uv <
// hi), plus, when own_outside, those outside the frame or behind the camera
uniform ivec4 photo_tile;
uniform ivec4 depth_tile;      // the photo pixels depth_map holds (u0, v0, w, h)
uniform vec4 own_rect;
uniform bool own_outside;
uniform float max_dist;        // horizontal distance limit in metres (<= 0: none)
uniform vec2 vis_tol;          // visibility tolerance: metres + fraction of z_cam

layout(location = 0) out vec4 color;
layout(location = 1) out vec4 info;

float depth_at(ivec2 p) {
    ivec2 wh = ivec2(photo_size);
    if (p.x < 0 || p.y < 0 || p.x >= wh.x || p.y >= wh.y) return -1.0;
    ivec2 q = clamp(p - depth_tile.xy, ivec2(0), depth_tile.zw - 1);
    float d = texelFetch(depth_map, q, 0).r;
    return d < 1.0 ? d * far_m : -1.0;   // -1 = the pixel sees no terrain
}

void main() {
    ivec2 cell = tile_offset + ivec2(gl_FragCoord.xy);
    vec2 xy = out_origin + (vec2(cell) + 0.5) * vec2(out_res.x, -out_res.y);
    float z;
    vec3 v_normal;
    bool on_dem = surface_at(xy, z, v_normal);
    vec3 p = vec3(xy, z);
    vec3 pc = cam_R * (cam_apparent(p) - cam_C);
    bool in_model;
    vec2 uv = cam_image_exact(pc, in_model);
    vec2 st = (uv - vec2(photo_tile.xy) + 0.5) / vec2(photo_tile.zw);   // in the tile
#if RESAMPLING == 2 || QUALITY
    // derivatives in uniform control flow: photo pixels per output cell
    vec2 st_dx = dFdx(st), st_dy = dFdy(st);
#endif
    bool inframe = in_model && uv.x >= -0.5 && uv.y >= -0.5 && uv.x <= photo_size.x - 0.5
                   && uv.y <= photo_size.y - 0.5;
    vec2 dxy = p.xy - cam_C.xy;
    bool near_enough = max_dist <= 0.0 || dot(dxy, dxy) <= max_dist * max_dist;
    // Reference depth: the nearest pixel's, or the bilinear one when larger (smooth
    // surfaces at grazing angles). A nearest pixel that sees no terrain has nothing in
    // front of the point (it lies on a skyline or in a sub-pixel sliver): seen. (No
    // branches around texture reads: llvmpipe would run them for every fragment anyway.)
    ivec2 i0 = ivec2(floor(uv));
    vec2 fr = uv - vec2(i0);
    float d00 = depth_at(i0), d10 = depth_at(i0 + ivec2(1, 0));
    float d01 = depth_at(i0 + ivec2(0, 1)), d11 = depth_at(i0 + ivec2(1, 1));
    float ref = fr.y < 0.5 ? (fr.x < 0.5 ? d00 : d10) : (fr.x < 0.5 ? d01 : d11);
    bool skyline = min(min(d00, d10), min(d01, d11)) < 0.0;  // do not blend the sky in
    if (!skyline) ref = max(ref, mix(mix(d00, d10, fr.x), mix(d01, d11, fr.x), fr.y));
    bool seen = inframe && near_enough
                && (ref < 0.0 || pc.z <= ref + vis_tol.x + vis_tol.y * pc.z);
    // one texture read per fragment; at skylines the nearest texel (read at its centre,
    // where the linear filter returns it exactly), so no sky is blended in
    ivec2 q = clamp(ivec2(floor(uv + 0.5)), ivec2(0), ivec2(photo_size) - 1);
    q = clamp(q - photo_tile.xy, ivec2(0), photo_tile.zw - 1);          // in the tile
    vec2 st_q = (vec2(q) + 0.5) / vec2(photo_tile.zw);
#if RESAMPLING == 0
    vec4 c = texelFetch(photo, q, 0);
#elif RESAMPLING == 1
    vec4 c = textureLod(photo, skyline ? st_q : st, 0.0);
#else
    // a helper fragment of the quad behind the camera has no footprint: level 0
    bool flat_ = skyline || any(isnan(vec4(st_dx, st_dy))) || any(isinf(vec4(st_dx, st_dy)));
    vec4 c = textureGrad(photo, skyline ? st_q : st,
                         flat_ ? vec2(0.0) : st_dx, flat_ ? vec2(0.0) : st_dy);
#endif
    bool owned = inframe ? all(greaterThanEqual(uv, own_rect.xy)) && all(lessThan(uv, own_rect.zw))
                         : own_outside;
    if (!owned) discard;
    seen = seen && on_dem;
    color = seen ? c : vec4(0.0);
#if QUALITY
    vec2 du = dFdx(uv), dv = dFdy(uv);
    float px_per_cell = abs(du.x * dv.y - du.y * dv.x);
    vec3 ray = p - vec3(cam_C.xy, cam_C.z);
    float dist = length(ray);
    float cosi = clamp(dot(-ray / dist, v_normal), -1.0, 1.0);
    float ground = px_per_cell > 0.0 && !isinf(px_per_cell)
                   ? sqrt(out_res.x * out_res.y / px_per_cell) : 0.0;
    info = on_dem ? vec4(seen ? 1.0 : 0.0, dist, degrees(acos(cosi)), ground) : vec4(0.0);
#else
    info = vec4(seen ? 1.0 : 0.0, 0.0, 0.0, 0.0);
#endif
}
#endif
