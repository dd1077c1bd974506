// The camera model of glmono/camera.py in GLSL (float for rasterisation, double for
// exact per-pixel rays). Included by the programs that project or cast rays.
// Uniform names start with cam_. Coordinates are relative to the scene's local origin.

uniform mat3 cam_R;          // world -> camera rotation (rows camera x, y, z)
uniform vec3 cam_C;          // projection centre
uniform vec4 cam_K;          // f, fy, cx, cy (pixels)
uniform vec4 cam_radial;     // k1, k2, k3, r_lim (radius past which the model is extended)
uniform vec2 cam_tangential; // p1, p2
uniform float cam_curv;      // c in z' = z - c D^2 (0 = curvature off)
uniform float cam_clearance; // horizontal radius (m) of the camera's own ground (0 = none)

// The camera's clearance (glmono.camera.Camera.clearance): a DEM vertex at xy (relative
// to the local origin) closer than cam_clearance to the camera horizontally is ignored by
// every pass, as if it were a hole (mesh_f64.glsl does the same in double precision).
bool cam_cleared(vec2 xy) {
    vec2 d = xy - cam_C.xy;
    return dot(d, d) < cam_clearance * cam_clearance;
}

// apparent position of a world point (curvature and refraction)
vec3 cam_apparent(vec3 p) {
    vec2 d = p.xy - cam_C.xy;
    return vec3(p.xy, p.z - cam_curv * dot(d, d));
}

vec2 cam_distort(vec2 xn) {
    float k1 = cam_radial.x, k2 = cam_radial.y, k3 = cam_radial.z;
    float p1 = cam_tangential.x, p2 = cam_tangential.y;
    float r2 = dot(xn, xn);
    float s = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
    return vec2(xn.x * s + 2.0 * p1 * xn.x * xn.y + p2 * (r2 + 2.0 * xn.x * xn.x),
                xn.y * s + p1 * (r2 + 2.0 * xn.y * xn.y) + 2.0 * p2 * xn.x * xn.y);
}

// Homogeneous distorted image position (pixels * w, w) of a camera-frame point.
// Inside r_lim it is the exact model; beyond it (and behind the camera) the radial
// function is continued linearly with its slope at r_lim, which keeps the mapping
// one-to-one so far-off vertices never fold back into the frame.
vec3 cam_image_h(vec3 pc) {
    float rl = cam_radial.w;
    float rxy = length(pc.xy);
    if (pc.z > 0.0 && rxy < rl * pc.z) {
        vec2 xd = cam_distort(pc.xy / pc.z);
        return vec3(cam_K.x * xd.x + cam_K.z, cam_K.y * xd.y + cam_K.w, 1.0) * pc.z;
    }
    vec2 dir = rxy > 0.0 ? pc.xy / rxy : vec2(1.0, 0.0);
    float k1 = cam_radial.x, k2 = cam_radial.y, k3 = cam_radial.z;
    float rl2 = rl * rl;
    float slope = 1.0 + rl2 * (3.0 * k1 + rl2 * (5.0 * k2 + rl2 * 7.0 * k3));
    vec2 offset = cam_distort(dir * rl) - dir * slope * rl;
    vec2 h = slope * pc.xy + offset * pc.z;  // (xd * z) for z > 0
    return vec3(cam_K.x * h.x + cam_K.z * pc.z, cam_K.y * h.y + cam_K.w * pc.z, pc.z);
}

// Distorted image position (pixels) of a camera-frame point by the exact model alone
// (no continuation): `inside` is false behind the camera or past r_lim, where no frame
// pixel looks (the position is then meaningless but finite where pc.z != 0). For passes
// that only need points seen in the frame: one branch-free evaluation of the model.
vec2 cam_image_exact(vec3 pc, out bool inside) {
    float rl_z = cam_radial.w * pc.z;
    inside = pc.z > 0.0 && dot(pc.xy, pc.xy) < rl_z * rl_z;
    vec2 xd = cam_distort(pc.xy * (1.0 / pc.z));
    return vec2(cam_K.x * xd.x + cam_K.z, cam_K.y * xd.y + cam_K.w);
}
