// GLSL 3.30 sources of the scene shader: body poses from a matrix texture buffer, patterned
// materials (wood grain, cloth, stone, brushed metal, printed labels), ambient + directional +
// camera fill light, and the owner id to a second (integer) colour attachment for segmentation.
// Material choices are made per vertex: llvmpipe runs every branch of a fragment shader for
// every pixel, so the fragment stage is one straight path with one texture sample.
#pragma once

namespace hiroc::render {

inline constexpr const char* kVertexShader = R"(#version 330 core
#extension GL_ARB_shader_viewport_layer_array : require
layout(location = 0) in vec3 a_pos;
layout(location = 1) in vec3 a_normal;
layout(location = 2) in vec3 a_color;
layout(location = 3) in ivec3 a_ids;  // body slot, material (mesh.h), owner
uniform samplerBuffer u_bodies;       // three rows of [R | t] per body
uniform int u_body_base;
uniform mat4 u_view_proj;
uniform int u_layer;                  // the view's layer of the layered framebuffer
uniform ivec3 u_backdrop;             // table, wall, floor pattern layers
uniform vec3 u_table_color;
uniform vec3 u_wall_color;
uniform vec3 u_floor_color;
out vec3 v_world;
out vec3 v_normal;
out vec3 v_pattern;                   // pattern coordinates (repeats), on the surface
out float v_band;                     // label height
flat out vec3 v_color;
flat out vec4 v_surface;              // pattern layer, pattern offset, pattern gain, label 0/1
flat out vec2 v_shine;                // specular strength, exponent
flat out int v_owner;
void main() {
  int b = (u_body_base + a_ids.x) * 3;
  vec4 r0 = texelFetch(u_bodies, b), r1 = texelFetch(u_bodies, b + 1), r2 = texelFetch(u_bodies, b + 2);
  vec4 p = vec4(a_pos, 1.0);
  v_world = vec3(dot(r0, p), dot(r1, p), dot(r2, p));
  v_normal = vec3(dot(r0.xyz, a_normal), dot(r1.xyz, a_normal), dot(r2.xyz, a_normal));
  v_band = a_pos.z;
  v_owner = a_ids.z;
  int m = a_ids.y;
  // defaults: plain, with a faint grain
  vec3 color = a_color;
  vec4 surface = vec4(3.0, 0.95, 0.07, 0.0);
  vec2 shine = vec2(0.04, 12.0);
  float scale = 4.0;
  vec3 at = a_pos;
  if (m == 1) {         // wood
    surface = vec4(0.0, 0.6, 0.55, 0.0);
    scale = 3.0;
  } else if (m == 2) {  // metal
    surface = vec4(4.0, 0.75, 0.3, 0.0);
    shine = vec2(0.5, 40.0);
    scale = 6.0;
  } else if (m == 3) {  // plastic
    shine = vec2(0.18, 24.0);
  } else if (m == 4) {  // printed label
    surface = vec4(5.0, 1.0, 0.0, 1.0);
    shine = vec2(0.12, 12.0);
    scale = 8.0;
  } else if (m >= 5) {  // backdrops, patterned in world coordinates
    int layer = m == 5 ? u_backdrop.x : (m == 6 ? u_backdrop.y : u_backdrop.z);
    color = m == 5 ? u_table_color : (m == 6 ? u_wall_color : u_floor_color);
    surface = vec4(float(layer), 0.75, 0.35, 0.0);
    scale = layer == 1 ? 4.0 : 1.5;
    at = v_world;
  }
  v_color = color;
  v_surface = surface;
  v_shine = shine;
  v_pattern = at * scale;
  gl_Position = u_view_proj * vec4(v_world, 1.0);
  gl_Layer = u_layer;
}
)";

inline constexpr const char* kFragmentShader = R"(#version 330 core
in vec3 v_world;
in vec3 v_normal;
in vec3 v_pattern;
in float v_band;
flat in vec3 v_color;
flat in vec4 v_surface;
flat in vec2 v_shine;
flat in int v_owner;
uniform sampler2DArray u_patterns;  // grey-level patterns (textures.h), one layer each
uniform vec3 u_cam_pos;
uniform vec3 u_ambient;
uniform vec3 u_light_dir;
uniform vec3 u_light_color;
layout(location = 0) out vec4 o_color;
layout(location = 1) out int o_owner;
void main() {
  vec3 n = normalize(v_normal);
  vec3 view = normalize(u_cam_pos - v_world);
  n = dot(n, view) < 0.0 ? -n : n;  // two-sided: the inner walls of bowls and drawers
  // the pattern is mapped onto the plane the surface faces most
  vec3 a = abs(n);
  vec2 uv = a.z > max(a.x, a.y) ? v_pattern.xy : (a.x > a.y ? v_pattern.yz : v_pattern.xz);
  float t = texture(u_patterns, vec3(uv, v_surface.x)).r;
  vec3 base = v_color * (v_surface.y + v_surface.z * t);
  // labels: a paper band round the middle with dark lines of text
  float band = v_surface.w * step(abs(v_band), 0.016);
  base = mix(base, vec3(0.93, 0.92, 0.86), 0.8 * band);
  base = mix(base, v_color * 0.35, band * step(0.6, t));
  vec3 l = normalize(u_light_dir);
  float diffuse = max(dot(n, l), 0.0);
  float fill = 0.25 * max(dot(n, view), 0.0);
  float highlight = v_shine.x * pow(max(dot(n, normalize(l + view)), 1e-4), v_shine.y);
  vec3 c = base * (u_ambient + u_light_color * diffuse + fill) + u_light_color * highlight;
  o_color = vec4(clamp(c, 0.0, 1.0), 1.0);
  o_owner = v_owner;
}
)";

}  // namespace hiroc::render
