#version 420 core
// Linear blend skinning of the fish on its bone chain (numpy reference: display/skinning.py).
// world = sum_i w_i * bones[id_i] * rest; normals by the blended rotation.
// Buffer format (display/scene.py FishGeometry): "3f 3f 2f 4i 4f 1f".

#define MAX_BONES 64

layout(std140, binding = 0) uniform Bones {
    mat4 bones[MAX_BONES];   // world-from-rest, one per bone
};

uniform mat4 u_view_proj;    // clip-from-world

layout(location = 0) in vec3 in_position;  // rest position, model frame (mm)
layout(location = 1) in vec3 in_normal;
layout(location = 2) in vec2 in_uv;
layout(location = 3) in ivec4 in_bones;
layout(location = 4) in vec4 in_weights;
layout(location = 5) in float in_fin;      // 0 body, 1 median fin, 2 pectoral fin

out vec3 v_world;
out vec3 v_normal;
out vec2 v_uv;
out float v_fin;

void main() {
    mat4 skin = in_weights.x * bones[in_bones.x]
              + in_weights.y * bones[in_bones.y]
              + in_weights.z * bones[in_bones.z]
              + in_weights.w * bones[in_bones.w];
    vec4 world = skin * vec4(in_position, 1.0);
    v_world = world.xyz;
    v_normal = mat3(skin) * in_normal;
    v_uv = in_uv;
    v_fin = in_fin;
    gl_Position = u_view_proj * world;
}
