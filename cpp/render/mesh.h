// Triangle meshes of the simulator's shapes for the renderer: boxes, capsules and spheres exactly
// as they collide, and smooth surfaces of revolution for round dishes and cans (whose collision
// geometry is a polygon of boxes). Vertices are in their body's frame.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <string>
#include <vector>

#include "cpp/sim/object_model.h"

namespace hiroc::render {

// Surface patterns the fragment shader draws (keyed on Appearance::texture).
enum Material : int32_t {
  kPlain = 0,
  kWood = 1,
  kMetal = 2,
  kPlastic = 3,
  kLabel = 4,   // a printed band round an upright package
  kTable = 5,   // per-env table top (background perturbation)
  kWall = 6,    // per-env walls
  kFloor = 7,   // per-env floor
};
Material MaterialFor(const std::string& texture);

struct Vertex {
  float pos[3];
  float normal[3];
  float color[3];
  int32_t body;      // slot in the env's body-matrix table (0 = the world frame)
  int32_t material;
  int32_t owner;     // segmentation id: object index, or World::kRobot / kScenery
};

struct MeshStyle {
  int32_t body = 0;
  int32_t owner = -2;
  Material material = kPlain;
  Eigen::Vector3f color{0.5f, 0.5f, 0.5f};
};

// Appends triangles (three vertices each, counter-clockwise from outside) to `out`.
void AppendShape(const sim::Shape& shape, const Eigen::Isometry3d& frame, const MeshStyle& style,
                 std::vector<Vertex>* out);
// A closed surface of revolution about the frame's z: `profile` is (radius, z) from the bottom
// centre round the outside to the top centre (inner walls included for open dishes).
void AppendLathe(const std::vector<Eigen::Vector2d>& profile, const Eigen::Isometry3d& frame,
                 const MeshStyle& style, std::vector<Vertex>* out);
// The lathe profile drawn for a round mesh kind ("bowl", "plate", "ramekin", "can") fitted to
// radius `r` and heights [z0, z1]; empty for other kinds (drawn from their shapes).
std::vector<Eigen::Vector2d> RoundProfile(const std::string& mesh, double r, double z0, double z1);

}  // namespace hiroc::render
