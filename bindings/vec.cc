// Binds cpp/vec/env_pool: the batched env pool. Output arrays are allocated by the Python wrapper
// (hiroc.envs.pool) and checked here against the pool's shapes; step, reset and render run with
// the GIL released, and a lock turns a second thread's call into a RuntimeError.
#include <pybind11/stl.h>

#include <cmath>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "bindings/array.h"
#include "cpp/vec/env_pool.h"

namespace py = pybind11;

namespace hiroc {
namespace {

using bind::CArray;
using vec::EnvPool;

struct Pool {
  Pool(const std::vector<tasks::TaskSpec>& specs, const vec::PoolConfig& c) : pool(specs, c) {}
  EnvPool pool;
  std::mutex busy;
};

struct Guard : bind::BusyGuard {
  explicit Guard(Pool& p)
      : BusyGuard(p.busy, "this env pool is in use by another thread; give each its own") {}
};

std::string Shape(const std::vector<py::ssize_t>& s) {
  std::string out = "(";
  for (size_t i = 0; i < s.size(); ++i) out += (i ? ", " : "") + std::to_string(s[i]);
  return out + (s.size() == 1 ? ",)" : ")");
}

// The buffer `name` of `buffers` (absent or None: nullptr), which must be C-contiguous, of dtype
// T and of shape `shape`.
template <typename T>
T* Buffer(const py::dict& buffers, const char* name, const std::vector<py::ssize_t>& shape) {
  if (!buffers.contains(name) || buffers[name].is_none()) return nullptr;
  py::array a = buffers[name];
  if (!py::isinstance<py::array_t<T>>(a) || !(a.flags() & py::array::c_style) || !a.writeable()) {
    throw py::value_error(std::string("buffer '") + name + "' must be a writeable C-contiguous " +
                          py::str(py::dtype::of<T>()).cast<std::string>() + " array");
  }
  std::vector<py::ssize_t> got(a.shape(), a.shape() + a.ndim());
  if (got != shape) {
    throw py::value_error(std::string("buffer '") + name + "' must have shape " + Shape(shape) +
                          ", got " + Shape(got));
  }
  return static_cast<T*>(a.mutable_data());
}

vec::StepBuffers Buffers(const EnvPool& p, const py::dict& b) {
  const py::ssize_t n = p.num_envs(), c = static_cast<py::ssize_t>(p.config().cameras.size()),
                    h = p.config().height, w = p.config().width;
  vec::StepBuffers out;
  out.rgb = Buffer<uint8_t>(b, "rgb", {n, c, h, w, 3});
  out.depth = Buffer<float>(b, "depth", {n, c, h, w});
  out.seg = Buffer<int32_t>(b, "seg", {n, c, h, w});
  out.proprio = Buffer<float>(b, "proprio", {n, vec::kProprioSize});
  out.reward = Buffer<float>(b, "reward", {n});
  out.terminated = Buffer<uint8_t>(b, "terminated", {n});
  out.truncated = Buffer<uint8_t>(b, "truncated", {n});
  out.success = Buffer<uint8_t>(b, "success", {n});
  out.physics_error = Buffer<uint8_t>(b, "physics_error", {n});
  out.subgoal_index = Buffer<int32_t>(b, "subgoal_index", {n});
  out.subgoal_done = Buffer<int32_t>(b, "subgoal_done", {n, p.max_subgoals()});
  out.episode_step = Buffer<int32_t>(b, "episode_step", {n});
  out.final_rgb = Buffer<uint8_t>(b, "final_rgb", {n, c, h, w, 3});
  out.final_depth = Buffer<float>(b, "final_depth", {n, c, h, w});
  out.final_seg = Buffer<int32_t>(b, "final_seg", {n, c, h, w});
  out.final_proprio = Buffer<float>(b, "final_proprio", {n, vec::kProprioSize});
  out.reset_mask = Buffer<uint8_t>(b, "reset_mask", {n});
  if (!p.config().render && (out.rgb || out.depth || out.seg)) {
    throw py::value_error("this pool was made without rendering; it has no images");
  }
  return out;
}

vec::AutoReset ParseAutoReset(const std::string& s) {
  if (s == "next_step") return vec::AutoReset::kNextStep;
  if (s == "same_step") return vec::AutoReset::kSameStep;
  if (s == "disabled") return vec::AutoReset::kDisabled;
  throw py::value_error("unknown autoreset mode '" + s + "'; choose next_step, same_step or disabled");
}

Eigen::Vector3f Vec3(const std::vector<double>& v, const char* what) {
  if (v.size() != 3) throw py::value_error(std::string(what) + " must have 3 values");
  return Eigen::Vector3f(static_cast<float>(v[0]), static_cast<float>(v[1]),
                         static_cast<float>(v[2]));
}

std::vector<double> List(const Eigen::Vector3f& v) { return {v.x(), v.y(), v.z()}; }

// The unperturbed look, in set_perturbation's terms: the Python side starts from it.
py::dict DefaultLook() {
  const render::SceneLook look;
  py::dict d;
  d["ambient"] = List(look.ambient);
  d["light_dir"] = List(look.light_dir);
  d["light_color"] = List(look.light_color);
  d["backdrop"] = std::vector<int>{static_cast<int>(look.table), static_cast<int>(look.wall),
                                   static_cast<int>(look.floor)};
  d["table_color"] = List(look.table_color);
  d["wall_color"] = List(look.wall_color);
  d["floor_color"] = List(look.floor_color);
  d["agentview_fovy"] = look.agentview_fovy_deg;
  return d;
}

}  // namespace

void InitVec(py::module_& m) {
  m.attr("PROPRIO_SIZE") = vec::kProprioSize;
  m.attr("DEFAULT_SCENE_LOOK") = DefaultLook();
  py::class_<Pool>(m, "EnvPool")
      .def(py::init([](const std::vector<tasks::TaskSpec>& specs, bool render, int height,
                       int width, const std::vector<std::string>& cameras,
                       const std::string& backend, const std::string& autoreset) {
             vec::PoolConfig c;
             c.render = render;
             c.height = height;
             c.width = width;
             c.cameras.clear();
             for (const std::string& name : cameras) c.cameras.push_back(render::ParseCamera(name));
             c.backend = render::ParseGlBackend(backend);
             c.auto_reset = ParseAutoReset(autoreset);
             py::gil_scoped_release release;
             return std::make_unique<Pool>(specs, c);
           }),
           py::arg("specs"), py::arg("render"), py::arg("height"), py::arg("width"),
           py::arg("cameras"), py::arg("backend"), py::arg("autoreset"))
      .def_property_readonly("num_envs", [](Pool& p) { return p.pool.num_envs(); })
      .def_property_readonly("max_subgoals", [](Pool& p) { return p.pool.max_subgoals(); })
      .def_property_readonly("backend", [](Pool& p) { return p.pool.backend_name(); })
      .def_property_readonly("state_sizes",
                             [](Pool& p) {
                               std::vector<int> s;
                               for (int i = 0; i < p.pool.num_envs(); ++i) {
                                 s.push_back(p.pool.env(i).world().StateSize());
                               }
                               return s;
                             })
      .def(
          "set_init_states",
          [](Pool& p, int i, CArray<double> states) {
            Guard g(p);
            if (i < 0 || i >= p.pool.num_envs()) throw py::index_error("env index out of range");
            if (states.ndim() != 2) throw py::value_error("init states must be (K, state_size)");
            std::vector<std::vector<double>> v(states.shape(0));
            for (py::ssize_t k = 0; k < states.shape(0); ++k) {
              v[k].assign(states.data(k, 0), states.data(k, 0) + states.shape(1));
            }
            p.pool.SetInitStates(i, std::move(v));
          },
          py::arg("env"), py::arg("states").noconvert())
      .def(
          "set_perturbation",
          [](Pool& p, int i, const std::vector<double>& ambient,
             const std::vector<double>& light_dir, const std::vector<double>& light_color,
             const std::vector<int>& backdrop, const std::vector<double>& table_color,
             const std::vector<double>& wall_color, const std::vector<double>& floor_color,
             CArray<double> agentview_offset, double agentview_fovy, const std::string& noise,
             int noise_level, double robot_init_std, double layout_shift) {
            Guard g(p);
            if (i < 0 || i >= p.pool.num_envs()) throw py::index_error("env index out of range");
            vec::Perturbation q;
            q.look.ambient = Vec3(ambient, "ambient");
            q.look.light_dir = Vec3(light_dir, "light_dir");
            q.look.light_color = Vec3(light_color, "light_color");
            if (backdrop.size() != 3) throw py::value_error("backdrop must be (table, wall, floor)");
            for (int b : backdrop) {
              if (b < 0 || b > 3) throw py::value_error("backdrop patterns are 0..3");
            }
            q.look.table = static_cast<render::Backdrop>(backdrop[0]);
            q.look.wall = static_cast<render::Backdrop>(backdrop[1]);
            q.look.floor = static_cast<render::Backdrop>(backdrop[2]);
            q.look.table_color = Vec3(table_color, "table_color");
            q.look.wall_color = Vec3(wall_color, "wall_color");
            q.look.floor_color = Vec3(floor_color, "floor_color");
            if (agentview_offset.ndim() != 2 || agentview_offset.shape(0) != 4 ||
                agentview_offset.shape(1) != 4) {
              throw py::value_error("agentview_offset must be a (4, 4) transform");
            }
            Eigen::Matrix4d t;
            for (int r = 0; r < 4; ++r) {
              for (int c = 0; c < 4; ++c) t(r, c) = agentview_offset.at(r, c);
            }
            q.look.agentview_offset.matrix() = t;
            if (!(agentview_fovy > 1 && agentview_fovy < 170)) {
              throw py::value_error("agentview_fovy must be in (1, 170) degrees");
            }
            q.look.agentview_fovy_deg = agentview_fovy;
            q.sensor_noise = !noise.empty();
            if (q.sensor_noise) q.noise_kind = render::ParseSensorNoise(noise);
            q.noise_level = noise_level;
            q.robot_init_std = robot_init_std;
            q.layout_shift = layout_shift;
            p.pool.SetPerturbation(i, q);
          },
          py::arg("env"), py::arg("ambient"), py::arg("light_dir"), py::arg("light_color"),
          py::arg("backdrop"), py::arg("table_color"), py::arg("wall_color"),
          py::arg("floor_color"), py::arg("agentview_offset"), py::arg("agentview_fovy"),
          py::arg("noise"), py::arg("noise_level"), py::arg("robot_init_std"),
          py::arg("layout_shift"))
      .def(
          "replace_task",
          [](Pool& p, int i, const tasks::TaskSpec& spec) {
            Guard g(p);
            if (i < 0 || i >= p.pool.num_envs()) throw py::index_error("env index out of range");
            py::gil_scoped_release release;
            p.pool.ReplaceTask(i, spec);
          },
          py::arg("env"), py::arg("spec"))
      .def(
          "reset",
          [](Pool& p, const std::vector<int>& ids, const std::vector<int>& init_index,
             const std::vector<int64_t>& seeds, const py::dict& buffers) {
            Guard g(p);
            const vec::StepBuffers out = Buffers(p.pool, buffers);
            py::gil_scoped_release release;
            p.pool.Reset(ids, init_index, seeds, out);
          },
          py::arg("ids"), py::arg("init_index"), py::arg("seeds"), py::arg("buffers"))
      .def(
          "step",
          [](Pool& p, CArray<double> actions, const py::dict& buffers,
             std::optional<CArray<uint8_t>> active) {
            Guard g(p);
            const py::ssize_t n = p.pool.num_envs();
            if (active && (active->ndim() != 1 || active->shape(0) != n)) {
              throw py::value_error("active must have shape (" + std::to_string(n) + ",)");
            }
            const uint8_t* mask = active ? active->data() : nullptr;
            if (actions.ndim() != 2 || actions.shape(0) != n || actions.shape(1) != 7) {
              throw py::value_error("actions must have shape (" + std::to_string(n) +
                                    ", 7), got " +
                                    Shape({actions.shape(), actions.shape() + actions.ndim()}));
            }
            const double* a = actions.data();
            for (py::ssize_t k = 0; k < n * 7; ++k) {
              if ((mask == nullptr || mask[k / 7]) && !std::isfinite(a[k])) {
                throw py::value_error("action of env " + std::to_string(k / 7) + " has " +
                                      (std::isnan(a[k]) ? "NaN" : "inf") + " at index " +
                                      std::to_string(k % 7) + "; every value must be finite");
              }
            }
            const vec::StepBuffers out = Buffers(p.pool, buffers);
            py::gil_scoped_release release;
            p.pool.Step(a, out, mask);
          },
          py::arg("actions").noconvert(), py::arg("buffers"), py::arg("active") = py::none())
      .def(
          "observe",
          [](Pool& p, const py::dict& buffers) {
            Guard g(p);
            const vec::StepBuffers out = Buffers(p.pool, buffers);
            py::gil_scoped_release release;
            p.pool.Observe(out);
          },
          py::arg("buffers"))
      .def(
          "set_state",
          [](Pool& p, int i, CArray<double> state) {
            Guard g(p);
            if (i < 0 || i >= p.pool.num_envs()) throw py::index_error("env index out of range");
            if (state.ndim() != 1) throw py::value_error("a state is a 1-D float64 array");
            for (py::ssize_t k = 0; k < state.size(); ++k) {
              if (!std::isfinite(state.data()[k])) {
                throw py::value_error("state[" + std::to_string(k) + "] is not finite");
              }
            }
            p.pool.SetState(i, std::vector<double>(state.data(), state.data() + state.size()));
          },
          py::arg("env"), py::arg("state").noconvert())
      .def(
          "table_z",
          [](Pool& p, int i) {
            if (i < 0 || i >= p.pool.num_envs()) throw py::index_error("env index out of range");
            return p.pool.env(i).table_z();
          },
          py::arg("env"))
      .def(
          "get_state",
          [](Pool& p, int i) {
            Guard g(p);
            if (i < 0 || i >= p.pool.num_envs()) throw py::index_error("env index out of range");
            const std::vector<double> s = p.pool.env(i).GetState();
            return py::array_t<double>(static_cast<py::ssize_t>(s.size()), s.data());
          },
          py::arg("env"));
}

}  // namespace hiroc
