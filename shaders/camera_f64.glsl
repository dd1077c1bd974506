// Double-precision pixel -> ray of glmono/camera.py (Camera.undistort and Camera.rays).
// Uniform names start with dcam_. Coordinates relative to the scene's local origin.

uniform dvec3 dcam_R0, dcam_R1, dcam_R2;  // rows of R (camera x, y, z in world axes)
uniform dvec3 dcam_C;                     // projection centre
uniform dvec4 dcam_K;                     // f, fy, cx, cy
uniform dvec3 dcam_radial;                // k1, k2, k3
uniform dvec2 dcam_tangential;            // p1, p2
uniform double dcam_rfold;                // fold radius (1e300 when none)
uniform double dcam_curv;                 // curvature coefficient c

dvec2 dcam_distort(dvec2 xn) {
    double k1 = dcam_radial.x, k2 = dcam_radial.y, k3 = dcam_radial.z;
    double p1 = dcam_tangential.x, p2 = dcam_tangential.y;
    double r2 = dot(xn, xn);
    double s = 1.0LF + r2 * (k1 + r2 * (k2 + r2 * k3));
    return dvec2(xn.x * s + 2.0LF * p1 * xn.x * xn.y + p2 * (r2 + 2.0LF * xn.x * xn.x),
                 xn.y * s + p1 * (r2 + 2.0LF * xn.y * xn.y) + 2.0LF * p2 * xn.x * xn.y);
}

// Undistort normalized distorted coordinates; false where the model has no ray.
bool dcam_undistort(dvec2 xd, out dvec2 xn) {
    double k1 = dcam_radial.x, k2 = dcam_radial.y, k3 = dcam_radial.z;
    double rd = length(xd);
    double hi = dcam_rfold < 1.0e299LF ? dcam_rfold : 1.0LF;
    if (dcam_rfold >= 1.0e299LF) {
        for (int i = 0; i < 60; i++) {
            double h2 = hi * hi;
            if (hi * (1.0LF + h2 * (k1 + h2 * (k2 + h2 * k3))) >= rd) break;
            hi *= 2.0LF;
        }
    }
    double lo = 0.0LF;
    double r = clamp(rd, lo, hi);
    for (int i = 0; i < 60; i++) {
        double r2 = r * r;
        double fr = r * (1.0LF + r2 * (k1 + r2 * (k2 + r2 * k3))) - rd;
        if (fr < 0.0LF) lo = r; else if (fr > 0.0LF) hi = r;
        double slope = 1.0LF + r2 * (3.0LF * k1 + r2 * (5.0LF * k2 + r2 * 7.0LF * k3));
        double rn = r - fr / slope;
        if (!(rn > lo && rn < hi)) rn = 0.5LF * (lo + hi);
        bool done = abs(rn - r) <= 1.0e-15LF * max(1.0LF, r);
        r = rn;
        if (done) break;
    }
    xn = rd > 0.0LF ? xd * (r / rd) : xd;
    double p1 = dcam_tangential.x, p2 = dcam_tangential.y;
    if (p1 != 0.0LF || p2 != 0.0LF) {
        for (int i = 0; i < 20; i++) {
            dvec2 e = dcam_distort(xn) - xd;
            double r2 = dot(xn, xn);
            double s = 1.0LF + r2 * (k1 + r2 * (k2 + r2 * k3));
            double sp = k1 + r2 * (2.0LF * k2 + 3.0LF * k3 * r2);
            double a = s + 2.0LF * xn.x * xn.x * sp + 2.0LF * p1 * xn.y + 6.0LF * p2 * xn.x;
            double b = 2.0LF * xn.x * xn.y * sp + 2.0LF * p1 * xn.x + 2.0LF * p2 * xn.y;
            double d = s + 2.0LF * xn.y * xn.y * sp + 6.0LF * p1 * xn.y + 2.0LF * p2 * xn.x;
            double det = a * d - b * b;
            dvec2 step = dvec2(d * e.x - b * e.y, a * e.y - b * e.x) / det;
            xn -= step;
            if (abs(step.x) + abs(step.y) < 1.0e-15LF) break;
        }
    }
    return length(dcam_distort(xn) - xd) < 1.0e-10LF && length(xn) < dcam_rfold;
}

// Ray direction (world axes, camera-z component 1, so the ray parameter is z_cam depth)
// of pixel (u, v); false where the pixel has no ray.
bool dcam_ray(dvec2 uv, out dvec3 dir) {
    dvec2 xd = dvec2((uv.x - dcam_K.z) / dcam_K.x, (uv.y - dcam_K.w) / dcam_K.y);
    dvec2 xn;
    bool ok = dcam_undistort(xd, xn);
    dir = xn.x * dcam_R0 + xn.y * dcam_R1 + dcam_R2;
    return ok;
}
