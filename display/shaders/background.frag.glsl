#version 420 core
// The tank's back wall: an image stretched over the visible screen.

uniform sampler2D u_image;

in vec2 v_uv;

layout(location = 0) out vec4 frag_color;

void main() {
    frag_color = vec4(texture(u_image, v_uv).rgb, 1.0);
}
