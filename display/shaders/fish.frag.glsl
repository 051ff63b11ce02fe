#version 420 core
// Textured fish in a lit tank: ambient + diffuse + a faint highlight, fins lit from both sides,
// colour fading toward the water with depth behind the glass (world Z = -depth).

uniform sampler2D u_texture;
uniform vec3 u_light_dir;     // toward the light, world frame
uniform vec3 u_eye;           // camera position, world mm
uniform float u_ambient;
uniform float u_diffuse;
uniform float u_specular;
uniform vec3 u_water;
uniform float u_fade_per_mm;
uniform bool u_fin_alpha;

in vec3 v_world;
in vec3 v_normal;
in vec2 v_uv;
in float v_fin;

layout(location = 0) out vec4 frag_color;

void main() {
    vec4 tex = texture(u_texture, v_uv);
    bool fin = v_fin > 0.5;
    if (fin && u_fin_alpha && tex.a < 0.5) {
        discard;
    }
    vec3 n = normalize(v_normal);
    vec3 to_eye = normalize(u_eye - v_world);
    if (fin && dot(n, to_eye) < 0.0) {
        n = -n;  // thin surfaces: the side facing the viewer
    }
    vec3 l = normalize(u_light_dir);
    float diffuse = max(dot(n, l), 0.0);
    float spec = pow(max(dot(n, normalize(l + to_eye)), 0.0), 24.0);
    vec3 base = tex.rgb;
    float alpha = 1.0;
    if (v_fin > 1.5) {
        // pectorals: pale and half transparent (drawn last, blended over the flank behind them)
        base = mix(base, vec3(0.85, 0.80, 0.68), 0.3);
        alpha = 0.45;
    }
    vec3 color = base * (u_ambient + u_diffuse * diffuse) + u_specular * spec * (fin ? 0.3 : 1.0);
    float keep = exp(-u_fade_per_mm * max(-v_world.z, 0.0));
    frag_color = vec4(mix(u_water, color, keep), alpha);
}
