// The large triangles of the compute depth map (shaders/depth_map.glsl: those too large
// to rasterise in one invocation, and those crossing the camera's plane), cut into small
// pieces on the CPU (glmono/tessellate.py) and drawn by the GL rasteriser into the same
// R32F texture with the blend equation MIN: z_cam / far_m of the nearest surface.
// Input: tile texel coordinates (x, y) and z_cam of each piece's vertices.

#if defined VERTEX_SHADER
in vec3 in_vertex;
uniform vec2 tile_size;        // texels
noperspective out float v_inv_z;
void main() {
    gl_Position = vec4(2.0 * in_vertex.xy / tile_size - 1.0, 0.0, 1.0);
    v_inv_z = 1.0 / in_vertex.z;  // 1 / z is linear in the image (perspective-correct)
}
#endif

#if defined FRAGMENT_SHADER
uniform float far_m;
noperspective in float v_inv_z;
out float depth;
void main() {
    depth = 1.0 / (v_inv_z * far_m);
}
#endif
