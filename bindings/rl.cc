// Binds cpp/rl: GRPO advantages and the fused PPO-clip loss. Shapes are checked by the Python
// wrappers (hiroc.rl); here we re-check sizes so a bad call cannot read out of bounds.
#include <pybind11/stl.h>

#include <optional>

#include <stdexcept>
#include <string>

#include "bindings/array.h"
#include "cpp/rl/advantages.h"
#include "cpp/rl/ppo_loss.h"

namespace py = pybind11;

namespace hiroc {
namespace {

using bind::CArray;

void CheckSize(const py::array& a, int64_t n, const char* name) {
  if (a.size() != n)
    throw py::value_error(std::string(name) + " must have " + std::to_string(n) + " elements");
}

}  // namespace

void InitRl(py::module_& m) {
  m.def(
      "group_advantages",
      [](CArray<double> scores, int64_t group_size, double eps, bool unbiased) {
        const int64_t n = scores.size();
        CArray<double> out(n);
        {
          py::gil_scoped_release release;
          rl::GroupAdvantages(scores.data(), n, group_size, eps, unbiased, out.mutable_data());
        }
        return out;
      },
      py::arg("scores").noconvert(), py::arg("group_size"), py::arg("eps"), py::arg("unbiased"));

  m.def(
      "hierarchical_advantages",
      [](CArray<double> task, CArray<double> sub, CArray<double> k, CArray<double> len,
         int64_t group_size, double eps, bool unbiased, bool per_group) {
        const int64_t n = task.size();
        CheckSize(sub, n, "subgoal_scores");
        CheckSize(k, n, "num_subgoals");
        CheckSize(len, n, "lengths");
        const int64_t nw = per_group ? n / group_size : 1;
        CArray<double> a_task(n), a_sub(n), comb(n), w_t(nw), w_s(nw);
        {
          py::gil_scoped_release release;
          rl::HierarchicalAdvantages(task.data(), sub.data(), k.data(), len.data(), n, group_size,
                                     eps, unbiased, per_group, a_task.mutable_data(),
                                     a_sub.mutable_data(), w_t.mutable_data(),
                                     w_s.mutable_data(), comb.mutable_data());
        }
        return py::make_tuple(a_task, a_sub, w_t, w_s, comb);
      },
      py::arg("task_rewards").noconvert(), py::arg("subgoal_scores").noconvert(),
      py::arg("num_subgoals").noconvert(), py::arg("lengths").noconvert(), py::arg("group_size"),
      py::arg("eps"), py::arg("unbiased"), py::arg("per_group"));

  m.def(
      "ppo_clip_loss",
      [](CArray<float> logits, CArray<int64_t> tokens, CArray<float> old_logp,
         CArray<float> advantages, CArray<float> mask, double temperature, double clip_low,
         double clip_high, double dual_clip, const std::string& agg,
         std::optional<CArray<float>> grad) {
        if (logits.ndim() != 3) throw py::value_error("logits must be (B, T, V)");
        const int64_t b = logits.shape(0), t = logits.shape(1), v = logits.shape(2);
        CheckSize(tokens, b * t, "tokens");
        CheckSize(old_logp, b * t, "old_logp");
        CheckSize(mask, b * t, "mask");
        const bool per_token = advantages.size() == b * t && advantages.ndim() == 2;
        if (!per_token) CheckSize(advantages, b, "advantages");
        if (grad) CheckSize(*grad, logits.size(), "grad");
        rl::PpoClipConfig cfg;
        cfg.temperature = temperature;
        cfg.clip_low = clip_low;
        cfg.clip_high = clip_high;
        cfg.dual_clip = dual_clip;
        if (agg == "token-mean") {
          cfg.agg = rl::LossAgg::kTokenMean;
        } else if (agg == "seq-mean-token-sum") {
          cfg.agg = rl::LossAgg::kSeqMeanTokenSum;
        } else if (agg == "seq-mean-token-mean") {
          cfg.agg = rl::LossAgg::kSeqMeanTokenMean;
        } else {
          throw py::value_error("unknown agg '" + agg + "'");
        }
        float* g = grad ? grad->mutable_data() : nullptr;
        rl::PpoClipResult r;
        {
          py::gil_scoped_release release;
          r = rl::PpoClipLoss(logits.data(), tokens.data(), old_logp.data(), advantages.data(),
                              per_token, mask.data(), b, t, v, cfg, g);
        }
        if (r.bad_token >= 0)
          throw py::value_error("token at index " + bind::IndexString(r.bad_token, tokens) +
                                " is outside [0, " + std::to_string(v) + ")");
        if (r.bad_logits >= 0)
          throw py::value_error("logits contain NaN or inf at token " +
                                bind::IndexString(r.bad_logits, tokens));
        py::dict d;
        d["loss"] = r.loss;
        d["clip_frac_high"] = r.clip_frac_high;
        d["clip_frac_low"] = r.clip_frac_low;
        d["dual_clip_frac"] = r.dual_clip_frac;
        d["approx_kl"] = r.approx_kl;
        d["entropy"] = r.entropy;
        d["num_tokens"] = r.num_tokens;
        return d;
      },
      py::arg("logits").noconvert(), py::arg("tokens").noconvert(),
      py::arg("old_logp").noconvert(), py::arg("advantages").noconvert(),
      py::arg("mask").noconvert(), py::arg("temperature"), py::arg("clip_low"),
      py::arg("clip_high"), py::arg("dual_clip"), py::arg("agg"), py::arg("grad") = py::none());
}

}  // namespace hiroc
