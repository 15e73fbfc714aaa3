#include "cpp/render/mesh.h"

#include <cmath>

namespace hiroc::render {
namespace {

using Eigen::Isometry3d;
using Eigen::Vector2d;
using Eigen::Vector3d;

constexpr double kPi = 3.14159265358979323846;
// Coarse on purpose: at 128x128 llvmpipe's cost is mostly per triangle, and a 12-gon reads as round.
constexpr int kCapsuleSegments = 10;  // around capsules and spheres
constexpr int kLatheSegments = 16;    // around dishes and cans, which fill more pixels
constexpr int kCapRings = 2;          // per hemisphere

void Push(const Isometry3d& frame, const MeshStyle& style, const Vector3d& p, const Vector3d& n,
          std::vector<Vertex>* out) {
  const Vector3d wp = frame * p;
  const Vector3d wn = (frame.linear() * n).normalized();
  Vertex v{};
  for (int i = 0; i < 3; ++i) {
    v.pos[i] = static_cast<float>(wp[i]);
    v.normal[i] = static_cast<float>(wn[i]);
    v.color[i] = style.color[i];
  }
  v.body = style.body;
  v.material = style.material;
  v.owner = style.owner;
  out->push_back(v);
}

// Two triangles a-b-c, a-c-d with per-corner normals.
void Quad(const Isometry3d& f, const MeshStyle& s, const Vector3d p[4], const Vector3d n[4],
          std::vector<Vertex>* out) {
  for (int i : {0, 1, 2, 0, 2, 3}) Push(f, s, p[i], n[i], out);
}

void Box(const Vector3d& h, const Isometry3d& f, const MeshStyle& s, std::vector<Vertex>* out) {
  for (int axis = 0; axis < 3; ++axis) {
    for (int sign : {-1, 1}) {
      Vector3d n = Vector3d::Zero();
      n[axis] = sign;
      const int u = (axis + 1) % 3, v = (axis + 2) % 3;
      Vector3d p[4], ns[4];
      const double us[4] = {-1, 1, 1, -1}, vs[4] = {-1, -1, 1, 1};
      for (int k = 0; k < 4; ++k) {
        p[k][axis] = sign * h[axis];
        p[k][u] = us[k] * h[u];
        p[k][v] = sign * vs[k] * h[v];
        ns[k] = n;
      }
      Quad(f, s, p, ns, out);
    }
  }
}

// Rings of (radius, z, normal r, normal z) revolved about z; consecutive rings form quads.
struct Ring {
  double r, z, nr, nz;
};

void Revolve(const std::vector<Ring>& rings, int segments, const Isometry3d& f,
             const MeshStyle& s, std::vector<Vertex>* out) {
  for (size_t i = 0; i + 1 < rings.size(); ++i) {
    const Ring& a = rings[i];
    const Ring& b = rings[i + 1];
    for (int k = 0; k < segments; ++k) {
      const double t0 = 2 * kPi * k / segments, t1 = 2 * kPi * (k + 1) / segments;
      const Vector3d p[4] = {{a.r * std::cos(t0), a.r * std::sin(t0), a.z},
                             {a.r * std::cos(t1), a.r * std::sin(t1), a.z},
                             {b.r * std::cos(t1), b.r * std::sin(t1), b.z},
                             {b.r * std::cos(t0), b.r * std::sin(t0), b.z}};
      const Vector3d n[4] = {{a.nr * std::cos(t0), a.nr * std::sin(t0), a.nz},
                             {a.nr * std::cos(t1), a.nr * std::sin(t1), a.nz},
                             {b.nr * std::cos(t1), b.nr * std::sin(t1), b.nz},
                             {b.nr * std::cos(t0), b.nr * std::sin(t0), b.nz}};
      // profiles run bottom to top round the outside, so this winding faces outward
      Quad(f, s, p, n, out);
    }
  }
}

void Capsule(double radius, double half, const Isometry3d& f, const MeshStyle& s,
             std::vector<Vertex>* out) {
  std::vector<Ring> rings;
  for (int i = 0; i <= kCapRings; ++i) {  // bottom cap, pole first
    const double a = -0.5 * kPi + 0.5 * kPi * i / kCapRings;
    rings.push_back({radius * std::cos(a), -half + radius * std::sin(a), std::cos(a), std::sin(a)});
  }
  for (int i = 0; i <= kCapRings; ++i) {  // top cap
    const double a = 0.5 * kPi * i / kCapRings;
    rings.push_back({radius * std::cos(a), half + radius * std::sin(a), std::cos(a), std::sin(a)});
  }
  Revolve(rings, kCapsuleSegments, f, s, out);
}

}  // namespace

Material MaterialFor(const std::string& texture) {
  if (texture == "wood") return kWood;
  if (texture == "metal") return kMetal;
  if (texture == "plastic") return kPlastic;
  if (texture == "table") return kTable;
  if (texture == "wall") return kWall;
  if (texture == "floor") return kFloor;
  if (texture.rfind("label_", 0) == 0) return kLabel;
  return kPlain;
}

void AppendShape(const sim::Shape& shape, const Isometry3d& frame, const MeshStyle& style,
                 std::vector<Vertex>* out) {
  switch (shape.type) {
    case sim::ShapeType::kBox:
      Box(shape.size, frame, style, out);
      break;
    case sim::ShapeType::kCapsule:
      Capsule(shape.size.x(), shape.size.y(), frame, style, out);
      break;
    case sim::ShapeType::kSphere:
      Capsule(shape.size.x(), 0, frame, style, out);
      break;
  }
}

void AppendLathe(const std::vector<Vector2d>& profile, const Isometry3d& frame,
                 const MeshStyle& style, std::vector<Vertex>* out) {
  // flat-shaded bands: each profile segment gets its own outward normal
  std::vector<Ring> rings;
  for (size_t i = 0; i + 1 < profile.size(); ++i) {
    const Vector2d d = profile[i + 1] - profile[i];
    if (d.norm() < 1e-9) continue;
    const Vector2d n = Vector2d(d.y(), -d.x()).normalized();
    rings = {{profile[i].x(), profile[i].y(), n.x(), n.y()},
             {profile[i + 1].x(), profile[i + 1].y(), n.x(), n.y()}};
    Revolve(rings, kLatheSegments, frame, style, out);
  }
}

std::vector<Vector2d> RoundProfile(const std::string& mesh, double r, double z0, double z1) {
  // unit profiles (radius fraction, height fraction), outside bottom-up then the inside top-down
  std::vector<Vector2d> unit;
  if (mesh == "bowl") {
    unit = {{0, 0},      {0.62, 0},    {0.8, 0.15},  {0.93, 0.45}, {1.0, 1.0},
            {0.93, 1.0}, {0.86, 0.55}, {0.7, 0.22},  {0.5, 0.14},  {0, 0.14}};
  } else if (mesh == "plate") {
    unit = {{0, 0}, {0.5, 0}, {0.6, 0.35}, {1.0, 1.0}, {0.94, 1.0}, {0.56, 0.5}, {0, 0.5}};
  } else if (mesh == "ramekin") {
    unit = {{0, 0}, {0.97, 0}, {1.0, 0.1}, {1.0, 1.0}, {0.85, 1.0}, {0.78, 0.2}, {0, 0.2}};
  } else if (mesh == "can") {
    unit = {{0, 0}, {0.95, 0}, {1.0, 0.04}, {1.0, 0.96}, {0.95, 1.0}, {0, 1.0}};
  } else {
    return {};
  }
  std::vector<Vector2d> out;
  for (const Vector2d& u : unit) out.push_back({u.x() * r, z0 + u.y() * (z1 - z0)});
  return out;
}

}  // namespace hiroc::render
