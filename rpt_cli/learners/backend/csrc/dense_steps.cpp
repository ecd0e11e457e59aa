// rpt's C++ gradient steps: a DQN/DDQN update (backend/dqn_steps.py, standing in for dqn.DQNLearner._stepwise_update)
// and a PPO update's epochs (backend/ppo_steps.py, for ppo.PPOLearner._ppo_epochs) in one call each, and the
// NaN/inf weight check.
//
// The arithmetic they carry is that of rpt_cli/learners/ppo.py and dqn.py, written again here: PPO's loss head
// (ppo.categorical and ppo.ppo_loss, forward and backward), the TD targets (dqn.dqn_target, dqn.double_dqn_target)
// and the Q loss (dqn.q_loss). backend/proof.py runs these steps only where the Python update is the code
// backend/written_for.json fingerprints and where they give its bits at a learner's first update; an edited update
// trains through autograd instead. A change to an update in rpt itself changes it here too, and the fingerprints
// (tests/test_fast_path.py).
//
// Two kinds of work are done here. Aten calls in the order and with the arguments autograd's backward of those
// losses and of SB3's MLPs makes (addmm's backward as mm products and a row sum, threshold_backward,
// tanh_backward, the loss kernels' own backward), so that their values come out of the same kernels. And loops in
// place of small kernels: the PPO head's elementwise ops, the DQN step's MSE head (mse_head) and Adam's step
// counters (count_steps): float32 operations whose result IEEE 754 fixes, in the kernels' order, compiled without
// fast-math or contraction into fused multiply-adds (native.py's flags). So the bits are autograd's:
// tests/test_densegrad.py holds whole updates to autograd's and tests/test_kernels.py the head. Built on first use
// by rpt_cli/learners/native.py; where it cannot be built, autograd runs.

#include <torch/extension.h>

#include <algorithm>
#include <cstring>
#include <cstdint>
#include <limits>
#include <optional>
#include <tuple>
#include <vector>

namespace {

using at::Tensor;
using TensorList = std::vector<Tensor>;

// Activation codes, as native.ACTIVATION_CODES (0: none).
constexpr int64_t kRelu = 1;
constexpr int64_t kTanh = 2;
constexpr int64_t kNoReduction = 0;  // torch's reduction enum: "none"
constexpr int64_t kMean = 1;         // "mean"

// A dense chain: W0, b0, W1, b1, ... and the activation after each layer; each weight's transposed view, the
// operand of its layer's addmm, made once per chain rather than once per pass (a view: the same operand).
struct Chain {
  const TensorList& params;
  const std::vector<int64_t>& acts;
  TensorList transposed;
  Chain(const TensorList& p, const std::vector<int64_t>& a) : params(p), acts(a) {
    transposed.reserve(acts.size());
    for (size_t i = 0; i < acts.size(); ++i) transposed.push_back(params[2 * i].t());
  }
  size_t layers() const { return acts.size(); }
  const Tensor& weight(size_t i) const { return params[2 * i]; }
  const Tensor& bias(size_t i) const { return params[2 * i + 1]; }
};

bool plain_float(const Tensor& t) {
  return t.device().type() == at::kCPU && t.scalar_type() == at::kFloat && t.is_contiguous();
}

Tensor layer(const Chain& c, size_t i, const Tensor& h) {
  Tensor y = at::addmm(c.bias(i), h, c.transposed[i]);
  if (c.acts[i] == kRelu) {
    at::relu_(y);
  } else if (c.acts[i] == kTanh) {
    at::tanh_(y);
  }
  return y;
}

// A chain's forward pass: its output and the inputs of each layer (x first).
std::pair<Tensor, TensorList> forward(const Chain& c, const Tensor& x) {
  TensorList inputs{x};
  inputs.reserve(c.layers() + 1);
  for (size_t i = 0; i < c.layers(); ++i) inputs.push_back(layer(c, i, inputs.back()));
  Tensor out = inputs.back();
  inputs.pop_back();
  return {out, inputs};
}

// A chain's output alone (densegrad.output).
Tensor output(const Chain& c, const Tensor& x) {
  Tensor h = x;
  for (size_t i = 0; i < c.layers(); ++i) h = layer(c, i, h);
  return h;
}

// A chain's backward pass from the gradient at its output: autograd's kernels in its engine's order.
TensorList backward(const Chain& c, const TensorList& inputs, const Tensor& out, const Tensor& grad) {
  const size_t n = c.layers();
  TensorList grads(2 * n);
  Tensor g = grad;
  for (size_t k = n; k-- > 0;) {
    const Tensor& y = k + 1 < n ? inputs[k + 1] : out;
    if (c.acts[k] == kRelu) {
      g = at::threshold_backward(g, y, 0);
    } else if (c.acts[k] == kTanh) {
      g = at::tanh_backward(g, y);
    }
    grads[2 * k] = g.t().mm(inputs[k]);
    grads[2 * k + 1] = g.sum(0);
    if (k > 0) g = g.mm(c.weight(k));
  }
  return grads;
}

// densegrad.clip_grad_norm: the 2-norm of the per-tensor 2-norms; every gradient times min(max_norm / (norm +
// 1e-6), 1), the division as Python's float / tensor makes it (the tensor's reciprocal times the float).
Tensor clip_grad_norm(TensorList& grads, double max_norm) {
  Tensor total = at::linalg_vector_norm(at::stack(at::_foreach_norm(grads, 2.0)), 2.0);
  Tensor coef = at::clamp(at::reciprocal(at::add(total, 1e-6)) * max_norm, std::nullopt, 1.0);
  at::_foreach_mul_(grads, coef);
  return total;
}

// The norm taken unclipped for the diagnostics (a DQN update's last step, as dqn_gradient_step's measure_norm).
Tensor measured_norm(const TensorList& grads) { return at::linalg_vector_norm(at::stack(at::_foreach_norm(grads))); }

// Adam's fused step, as base.optimizer_step makes it: the counters' increment by a tensor 1, then the kernel.
// The gradients are handed to the parameters first, as densegrad.set_grads does.
struct Adam {
  TensorList exp_avgs, exp_avg_sqs, steps;
  Tensor one;
  double lr, beta1, beta2, eps;
};

// The counters' increment, _foreach_add_(steps, one): each counter plus one's value (float32 plus float32, or
// float64 plus the float32 widened, one addition either way), in place where every counter is a 0-d float32 or
// float64 CPU tensor and one a 0-d float32 CPU tensor, with the version bump an in-place op makes; else the call.
void count_steps(TensorList& steps, const Tensor& one) {
  bool plain = one.device().type() == at::kCPU && one.scalar_type() == at::kFloat && one.dim() == 0;
  for (const Tensor& s : steps) {
    plain = plain && s.device().type() == at::kCPU && s.dim() == 0 &&
            (s.scalar_type() == at::kFloat || s.scalar_type() == at::kDouble);
  }
  if (!plain) {
    at::_foreach_add_(steps, TensorList(steps.size(), one));
    return;
  }
  const float inc = *one.const_data_ptr<float>();
  for (Tensor& s : steps) {
    if (s.scalar_type() == at::kFloat) {
      *s.data_ptr<float>() += inc;
    } else {
      *s.data_ptr<double>() += static_cast<double>(inc);
    }
    s.unsafeGetTensorImpl()->bump_version();
  }
}

void adam_step(TensorList& params, const TensorList& grads, Adam& a) {
  for (size_t j = 0; j < params.size(); ++j) params[j].mutable_grad() = grads[j];
  count_steps(a.steps, a.one);
  at::_fused_adam_(params, grads, a.exp_avgs, a.exp_avg_sqs, {}, a.steps, a.lr, a.beta1, a.beta2, 0.0, a.eps,
                   /*amsgrad=*/false, /*maximize=*/false, std::nullopt, std::nullopt);
}

// The Q loss's head for the MSE loss as one loop, on contiguous float32 CPU tensors (out (n, A), index
// (n, 1) int64, target (n, 1), one 0-d): current = gather(out, 1, index); its gradient mse_loss_backward(one,
// current, target, mean) = ((current - target) * float32(2 / n)) * one, the kernel's float32 operations (2 / n
// rounded to float32 first, as there; one is the update's constant 1, so the last product leaves x as it is);
// and gather's backward, zeros with that gradient scatter-added at each row's action (0 + v, so a -0.0 becomes
// +0.0 as it does there). Undefined tensors where the inputs are not of that kind (the caller then makes the
// kernels' calls). An action out of range raises, as gather does.
std::pair<Tensor, Tensor> mse_head(const Tensor& out, const Tensor& index, const Tensor& target, const Tensor& one) {
  const int64_t n = out.dim() == 2 ? out.size(0) : -1;
  if (!plain_float(out) || !plain_float(target) || !plain_float(one) || one.dim() != 0 || n < 1 ||
      target.dim() != 2 || target.size(0) != n || target.size(1) != 1 || index.scalar_type() != at::kLong ||
      !index.is_contiguous() || index.device().type() != at::kCPU || index.dim() != 2 || index.size(0) != n ||
      index.size(1) != 1) {
    return {};
  }
  const int64_t n_actions = out.size(1);
  Tensor current = at::empty({n, 1}, out.options());
  Tensor grad_out = at::zeros(out.sizes(), out.options());
  const float norm = static_cast<float>(2.0 / static_cast<double>(n));
  const float seed = *one.const_data_ptr<float>();
  const float* q = out.const_data_ptr<float>();
  const int64_t* a = index.const_data_ptr<int64_t>();
  const float* t = target.const_data_ptr<float>();
  float* c = current.data_ptr<float>();
  float* g = grad_out.data_ptr<float>();
  for (int64_t i = 0; i < n; ++i) {
    TORCH_CHECK_INDEX(a[i] >= 0 && a[i] < n_actions, "action index out of range");
    c[i] = q[i * n_actions + a[i]];
    g[i * n_actions + a[i]] = 0.0f + ((c[i] - t[i]) * norm) * seed;
  }
  return {current, grad_out};
}

// The online net's step towards target, from its forward pass (out, inputs) on the
// observations. Returns current (Q of the replayed actions) and the norm where one is taken.
std::pair<Tensor, std::optional<Tensor>> fit(TensorList& params, const Chain& chain, const Tensor& out,
                                             const TensorList& inputs, const Tensor& actions, const Tensor& target,
                                             bool huber, std::optional<double> max_grad_norm, bool measure_norm,
                                             Adam& adam) {
  Tensor index = actions.scalar_type() == at::kLong ? actions : actions.to(at::kLong);
  Tensor current, grad_out;
  if (!huber) std::tie(current, grad_out) = mse_head(out, index, target, adam.one);
  if (!current.defined()) {
    current = at::gather(out, 1, index);
    // d loss = 1: the same 0-d float32 1 as the counters' increment.
    Tensor grad_current = huber ? at::smooth_l1_loss_backward(adam.one, current, target, kMean, 1.0)
                                : at::mse_loss_backward(adam.one, current, target, kMean);
    grad_out = at::zeros(out.sizes(), out.options()).scatter_add_(1, index, grad_current);
  }
  TensorList grads = backward(chain, inputs, out, grad_out);
  std::optional<Tensor> norm;
  if (max_grad_norm.has_value()) {
    norm = clip_grad_norm(grads, *max_grad_norm);
  } else if (measure_norm) {
    norm = measured_norm(grads);
  }
  adam_step(params, grads, adam);
  return {current, norm};
}

Tensor loss_kernel(bool huber, const Tensor& current, const Tensor& target, int64_t reduction) {
  return huber ? at::smooth_l1_loss(current, target, reduction, 1.0) : at::mse_loss(current, target, reduction);
}

// Each step's loss, taken after the update. row_means: one elementwise pass and one row
// mean per up to max_blocks steps (where dqn_steps._row_means_exact found they give each step the kernel's own
// mean); else one mean per step.
Tensor loss_values(const TensorList& currents, const TensorList& targets, bool huber, bool row_means,
                   int64_t max_blocks) {
  if (currents.empty()) return at::empty({0});
  if (!row_means) {
    TensorList each;
    for (size_t i = 0; i < currents.size(); ++i) each.push_back(loss_kernel(huber, currents[i], targets[i], kMean));
    return at::stack(each);
  }
  const int64_t rows = currents[0].size(0), n = static_cast<int64_t>(currents.size());
  TensorList means;
  for (int64_t first = 0; first < n; first += max_blocks) {
    const int64_t last = std::min(n, first + max_blocks);
    TensorList c(currents.begin() + first, currents.begin() + last), t(targets.begin() + first, targets.begin() + last);
    means.push_back(loss_kernel(huber, at::cat(c), at::cat(t), kNoReduction).view({-1, rows}).mean(1));
  }
  return at::cat(means);
}

// base.all_finite for float32 CPU tensors: 1 where no element is NaN or inf (an exponent of all ones), 0 where one
// is, -1 where a tensor is not contiguous float32 on the CPU (the caller then checks in Python). A decision, not a
// value: any exact test gives the same answer.
int64_t all_finite(const TensorList& tensors) {
  for (const Tensor& t : tensors) {
    if (t.device().type() != at::kCPU || t.scalar_type() != at::kFloat || !t.is_contiguous()) return -1;
  }
  constexpr uint32_t kExponent = 0x7f800000u;
  for (const Tensor& t : tensors) {
    const uint32_t* bits = reinterpret_cast<const uint32_t*>(t.data_ptr<float>());
    // An OR of comparisons, which compilers vectorise on any target (a max of unsigned ints needs SSE4.1).
    uint32_t bad = 0;
    for (int64_t i = 0, n = t.numel(); i < n; ++i) bad |= static_cast<uint32_t>((bits[i] & kExponent) == kExponent);
    if (bad != 0) return 0;
  }
  return 1;
}

// dqn_steps.update: an update's target blends and gradient steps on the minibatches of
// one replay block (minibatch i is rows i * size ...). segments: per run of steps sharing one target net, whether
// a blend comes first (blend_first) and its steps (lengths). stacked: how many minibatches one target pass takes
// (densegrad.rows_independent); together: a double-Q step's online pass takes observations and next observations
// in one pass. coef: (1 - done) * gamma, made by the caller. Returns, per step, current, target and the norm
// (undefined where none was taken: norms only when clipping, or on the last step when measure_last), and the
// steps' loss values (loss_values: row_means and max_loss_blocks as the caller decides them).
std::tuple<TensorList, TensorList, std::vector<std::optional<Tensor>>, Tensor> dqn_update(
    TensorList online, std::vector<int64_t> codes, TensorList target_params, std::vector<int64_t> target_codes,
    Tensor observations, Tensor actions, Tensor next_observations, Tensor rewards, Tensor coef,
    std::vector<bool> blend_first, std::vector<int64_t> lengths, int64_t size, int64_t stacked, bool double_q,
    bool together, bool huber, std::optional<double> max_grad_norm, bool measure_last, double keep, double tau,
    bool row_means, int64_t max_loss_blocks, TensorList exp_avgs, TensorList exp_avg_sqs, TensorList steps,
    Tensor one, double lr, double beta1, double beta2, double eps) {
  at::NoGradGuard no_grad;
  Chain chain{online, codes};
  Chain target_chain{target_params, target_codes};
  Adam adam{std::move(exp_avgs), std::move(exp_avg_sqs), std::move(steps), one, lr, beta1, beta2, eps};
  int64_t total = 0;
  for (int64_t length : lengths) total += length;
  auto per_minibatch = [&](const Tensor& t) {
    std::vector<int64_t> shape{total, size};
    for (int64_t d = 1; d < t.dim(); ++d) shape.push_back(t.size(d));
    return t.view(shape).unbind(0);
  };
  TensorList obs = per_minibatch(observations), acts = per_minibatch(actions);
  TensorList next_obs, rews, coefs, both;
  if (double_q) {
    next_obs = per_minibatch(next_observations);
    rews = per_minibatch(rewards);
    coefs = per_minibatch(coef);
    if (together) {
      // Each minibatch's observations, then its next observations: the rows of its online pass.
      Tensor halves = at::cat({observations.view({total, size, -1}), next_observations.view({total, size, -1})}, 1);
      for (const Tensor& rows : halves.unbind(0)) both.push_back(rows.view({2 * size, -1}));
    }
  }
  TensorList currents, targets;
  std::vector<std::optional<Tensor>> norms;
  int64_t k = 0;
  for (size_t s = 0; s < lengths.size(); ++s) {
    if (blend_first[s]) {
      // SB3's polyak_update as two foreach calls (dqn.DQNLearner._blend_target).
      at::_foreach_mul_(target_params, keep);
      at::_foreach_add_(target_params, online, tau);
    }
    for (int64_t first = k; first < k + lengths[s]; first += stacked) {
      const int64_t count = std::min(stacked, k + lengths[s] - first);
      Tensor next_q_target = output(target_chain, next_observations.slice(0, first * size, (first + count) * size));
      TensorList per_step;
      if (double_q) {
        per_step = next_q_target.view({count, size, -1}).unbind(0);
      } else {
        Tensor rows_rewards = rewards.slice(0, first * size, (first + count) * size);
        Tensor rows_coef = coef.slice(0, first * size, (first + count) * size);
        Tensor stacked_targets = rows_rewards + rows_coef * next_q_target.amax(1, true);
        per_step = stacked_targets.view({count, size, 1}).unbind(0);
      }
      for (int64_t j = 0; j < count; ++j) {
        const int64_t i = first + j;
        Tensor out, target;
        TensorList inputs;
        if (double_q) {
          Tensor greedy;
          if (together) {
            auto [both_out, both_inputs] = forward(chain, both[i]);
            out = both_out.slice(0, 0, size);
            for (const Tensor& x : both_inputs) inputs.push_back(x.slice(0, 0, size));
            greedy = both_out.slice(0, size).argmax(1, true);
          } else {
            greedy = output(chain, next_obs[i]).argmax(1, true);
          }
          target = rews[i] + coefs[i] * per_step[j].gather(1, greedy);
        } else {
          target = per_step[j];
        }
        if (!out.defined()) std::tie(out, inputs) = forward(chain, obs[i]);
        auto [current, norm] =
            fit(online, chain, out, inputs, acts[i], target, huber, max_grad_norm, measure_last && i + 1 == total, adam);
        currents.push_back(current);
        targets.push_back(target);
        norms.push_back(norm);
      }
    }
    k += lengths[s];
  }
  return {currents, targets, norms, loss_values(currents, targets, huber, row_means, max_loss_blocks)};
}

// dqn.sample_block's rows of a replay buffer, and the TD coefficient the update makes of them. The buffer's
// arrays, (buffer_size, 1, ...) each, C-contiguous, come as tensors that share their memory (torch.from_numpy);
// rows are the draws (numpy's, as SB3's sampler makes them). Returns observations, actions and next observations
// (row r of each array, its own dtype), done = dones * (1 - timeouts), rewards, and coef = (1 - done) * gamma, the
// last three as (n, 1) float32. Copies of rows, and float32 operations whose result IEEE 754 fixes (the float32
// ops numpy and torch make, gamma rounded to float32 as torch rounds a Python scalar): the same values.
Tensor gather_rows(const Tensor& array, const int64_t* rows, int64_t n) {
  TORCH_CHECK(array.is_contiguous() && array.dim() >= 2 && array.size(1) == 1,
              "a replay array: (buffer_size, 1, ...), contiguous");
  std::vector<int64_t> shape{n};
  for (int64_t d = 2; d < array.dim(); ++d) shape.push_back(array.size(d));
  if (array.dim() == 2) shape.push_back(1);
  Tensor out = at::empty(shape, array.options());
  const int64_t bytes = array.stride(0) * static_cast<int64_t>(array.element_size());
  const int64_t upper = array.size(0);
  const char* from = static_cast<const char*>(array.const_data_ptr());
  char* to = static_cast<char*>(out.data_ptr());
  for (int64_t i = 0; i < n; ++i) {
    TORCH_CHECK_INDEX(rows[i] >= 0 && rows[i] < upper, "replay row out of range");
    std::memcpy(to + i * bytes, from + rows[i] * bytes, bytes);
  }
  return out;
}

std::tuple<Tensor, Tensor, Tensor, Tensor, Tensor, Tensor> replay_rows(
    const Tensor& observations, const Tensor& actions, const Tensor& next_observations, const Tensor& dones,
    const Tensor& timeouts, const Tensor& rewards, const Tensor& rows, double gamma) {
  TORCH_CHECK(rows.scalar_type() == at::kLong && rows.is_contiguous() && rows.dim() == 1, "rows: 1-D int64");
  for (const Tensor* t : {&dones, &timeouts, &rewards}) {
    TORCH_CHECK(t->scalar_type() == at::kFloat && t->dim() == 2, "dones, timeouts, rewards: (size, 1) float32");
  }
  const int64_t n = rows.size(0);
  const int64_t* r = rows.const_data_ptr<int64_t>();
  Tensor obs = gather_rows(observations, r, n), acts = gather_rows(actions, r, n);
  Tensor next_obs = gather_rows(next_observations, r, n), rews = gather_rows(rewards, r, n);
  Tensor terminal = gather_rows(dones, r, n), timeout = gather_rows(timeouts, r, n);
  Tensor done = at::empty({n, 1}, terminal.options()), coef = at::empty({n, 1}, terminal.options());
  const float g = static_cast<float>(gamma);
  const float* d = terminal.const_data_ptr<float>();
  const float* t = timeout.const_data_ptr<float>();
  float* done_out = done.data_ptr<float>();
  float* coef_out = coef.data_ptr<float>();
  for (int64_t i = 0; i < n; ++i) {
    done_out[i] = d[i] * (1.0f - t[i]);
    coef_out[i] = (1.0f - done_out[i]) * g;
  }
  return {obs, acts, next_obs, done, rews, coef};
}

// PPO's loss head (ppo.categorical, ppo.ppo_loss), from the actor's raw logits to their gradient. Its torch
// kernels (logsumexp, mean, std, softmax and its backward, exp, row sums) are torch's; the elementwise ops between
// them are loops here, in float32, each line the op it stands for, with only operations whose result IEEE 754
// fixes (+ - * /, comparisons, selections), compiled without fast-math or contraction (native.py's flags).
struct Head {
  Tensor lse, logits, log_prob, clamped, probs, normalized, log_ratio, ratio, unclipped, clipped, grad_raw;
};

Head ppo_head(const Tensor& raw, const Tensor& actions, const Tensor& old_log_prob, const Tensor& advantages,
              bool normalize_advantage, double clip_range, double ent_coef) {
  const int64_t n = raw.size(0), n_actions = raw.size(1);
  const float f32_min = std::numeric_limits<float>::lowest();
  Head h;
  h.lse = at::logsumexp(raw, {-1}, true);
  const bool normalize = normalize_advantage && n > 1;
  float mean = 1.0f, std_eps = 1.0f;
  if (normalize) {
    mean = advantages.mean().item<float>();
    std_eps = (advantages.std() + 1e-8).item<float>();
  }
  h.logits = at::empty_like(raw);
  h.clamped = at::empty_like(raw);
  h.log_prob = at::empty_like(old_log_prob);
  h.log_ratio = at::empty_like(old_log_prob);
  h.normalized = at::empty_like(old_log_prob);
  const float* r = raw.data_ptr<float>();
  const float* lse = h.lse.data_ptr<float>();
  const int64_t* act = actions.data_ptr<int64_t>();
  const float* old = old_log_prob.data_ptr<float>();
  const float* adv = advantages.data_ptr<float>();
  float* logits = h.logits.data_ptr<float>();
  float* clamped = h.clamped.data_ptr<float>();
  float* log_prob = h.log_prob.data_ptr<float>();
  float* log_ratio = h.log_ratio.data_ptr<float>();
  float* normalized = h.normalized.data_ptr<float>();
  for (int64_t i = 0; i < n; ++i) {
    // logits = raw - lse; clamped = clamp(logits, min=f32_min), NaN kept.
    for (int64_t j = 0; j < n_actions; ++j) {
      const float x = r[i * n_actions + j] - lse[i];
      logits[i * n_actions + j] = x;
      clamped[i * n_actions + j] = (x != x || x >= f32_min) ? x : f32_min;
    }
    const int64_t a = act[i];
    TORCH_CHECK_INDEX(a >= 0 && a < n_actions, "action index out of range");
    log_prob[i] = logits[i * n_actions + a];
    log_ratio[i] = logits[i * n_actions + a] - old[i];
    normalized[i] = normalize ? (adv[i] - mean) / std_eps : adv[i];
  }
  h.probs = at::softmax(h.logits, -1);
  h.ratio = at::exp(h.log_ratio);
  // The backward's constants: -mean's gradient at each element, minimum's share at a tie, and the gradient at each
  // product clamped * probs of the entropy's sum, -(-ent_coef / n); rounded in float32 as torch's ops round them.
  const float grad_min = -1.0f / static_cast<float>(n);
  const float grad_half = grad_min / 2.0f;
  const float grad_entropy = -(-(1.0f * static_cast<float>(ent_coef)) / static_cast<float>(n));
  const float low = static_cast<float>(1.0 - clip_range), high = static_cast<float>(1.0 + clip_range);
  h.unclipped = at::empty_like(old_log_prob);
  h.clipped = at::empty_like(old_log_prob);
  Tensor grad_log_prob = at::empty_like(old_log_prob);
  Tensor grad_probs = at::empty_like(raw), grad_clamp = at::empty_like(raw);
  const float* ratio = h.ratio.data_ptr<float>();
  const float* probs = h.probs.data_ptr<float>();
  float* unclipped = h.unclipped.data_ptr<float>();
  float* clipped = h.clipped.data_ptr<float>();
  float* g_log_prob = grad_log_prob.data_ptr<float>();
  float* g_probs = grad_probs.data_ptr<float>();
  float* g_clamp = grad_clamp.data_ptr<float>();
  for (int64_t i = 0; i < n; ++i) {
    const float q = ratio[i], b = normalized[i];
    const float kept = q != q ? q : (q < low ? low : (q > high ? high : q));
    const float u = b * q, c = b * kept;
    unclipped[i] = u;
    clipped[i] = c;
    const float share = u == c ? grad_half : grad_min;
    const float g_u = u > c ? 0.0f : share;
    const float g_c = u < c ? 0.0f : share;
    const float g_ratio = g_u * b + ((q >= low && q <= high) ? g_c * b : 0.0f);
    g_log_prob[i] = g_ratio * q;
    for (int64_t j = 0; j < n_actions; ++j) {
      const int64_t k = i * n_actions + j;
      g_probs[k] = grad_entropy * clamped[k];
      g_clamp[k] = logits[k] >= f32_min ? grad_entropy * probs[k] : 0.0f;
    }
  }
  Tensor grad_softmax = at::_softmax_backward_data(grad_probs, h.probs, -1, at::kFloat);
  // The logits' three gradients in autograd's order, (clamp's + softmax's) + gather's (0 + g at the taken action,
  // as its scatter_add into zeros gives), and their negation, whose row sums are the logsumexp's gradient.
  Tensor grad_logits = at::empty_like(raw), negated = at::empty_like(raw);
  const float* g_soft = grad_softmax.data_ptr<float>();
  float* g_logits = grad_logits.data_ptr<float>();
  float* neg = negated.data_ptr<float>();
  for (int64_t i = 0; i < n; ++i) {
    for (int64_t j = 0; j < n_actions; ++j) {
      const int64_t k = i * n_actions + j;
      const float g = (g_clamp[k] + g_soft[k]) + (j == act[i] ? 0.0f + g_log_prob[i] : 0.0f);
      g_logits[k] = g;
      neg[k] = -g;
    }
  }
  Tensor grad_lse = negated.sum({-1}, true);
  Tensor exp_logits = h.logits.exp();
  h.grad_raw = at::empty_like(raw);
  const float* g_lse = grad_lse.data_ptr<float>();
  const float* e = exp_logits.data_ptr<float>();
  float* out = h.grad_raw.data_ptr<float>();
  for (int64_t i = 0; i < n; ++i) {
    for (int64_t j = 0; j < n_actions; ++j) {
      const int64_t k = i * n_actions + j;
      out[k] = g_logits[k] + g_lse[i] * e[k];
    }
  }
  return h;
}

// PPO's settings that a minibatch needs, and where its gradients go.
struct PPOSetup {
  bool normalize_advantage;
  double clip_range, ent_coef;
  const Tensor& vf_coef;  // the value loss's 0-d scale
  const std::vector<int64_t>& slot_chain;  // per optimiser parameter: its chain (0 actor, 1 critic) ...
  const std::vector<int64_t>& slot_index;  // ... and its index there
  double max_grad_norm;
};

// One PPO minibatch: forward, the loss head, the backward, the clip and Adam. Returns the loss's
// terms in ppo_steps._PPOTerms' order (lse, logits, action_index, log_prob, clamped, probs, values, returns,
// advantages as normalised, log_ratio, ratio, unclipped, clipped) and the norm before clipping.
std::pair<TensorList, Tensor> minibatch(const PPOSetup& ppo, const Chain& actor_chain, const Chain& critic_chain,
                                        TensorList& params, Adam& adam, const Tensor& obs, const Tensor& actions,
                                        const Tensor& old_log_prob, const Tensor& advantages, const Tensor& returns) {
  auto [raw, actor_inputs] = forward(actor_chain, obs);
  auto [value_out, critic_inputs] = forward(critic_chain, obs);
  Head h = ppo_head(raw, actions, old_log_prob, advantages, ppo.normalize_advantage, ppo.clip_range, ppo.ent_coef);
  // value_loss = mse(returns, values), scaled by vf_coef.
  Tensor values = value_out.flatten();
  Tensor grad_values = at::mse_loss_backward(ppo.vf_coef, values, returns, kMean);
  TensorList per_chain[2] = {backward(actor_chain, actor_inputs, raw, h.grad_raw),
                             backward(critic_chain, critic_inputs, value_out, grad_values.reshape(value_out.sizes()))};
  TensorList grads;
  grads.reserve(ppo.slot_chain.size());
  for (size_t j = 0; j < ppo.slot_chain.size(); ++j) grads.push_back(per_chain[ppo.slot_chain[j]][ppo.slot_index[j]]);
  Tensor norm = clip_grad_norm(grads, ppo.max_grad_norm);
  adam_step(params, grads, adam);
  TensorList terms{h.lse,     h.logits,     actions.unsqueeze(-1), h.log_prob, h.clamped,   h.probs,  values,
                   returns,   h.normalized, h.log_ratio,           h.ratio,    h.unclipped, h.clipped};
  return {terms, norm};
}

// ppo.PPOLearner._ppo_epochs: per epoch's order (an int64 permutation of the
// rollout's rows), its minibatches of batch_size rows, either sliced from the epoch's rows gathered once (by_epoch)
// or gathered one by one. fields: observations, actions, old log-probabilities, advantages, returns. Returns each
// minibatch's terms and norm (as minibatch()), in order.
std::pair<std::vector<TensorList>, TensorList> ppo_update(
    const TensorList& actor, const std::vector<int64_t>& actor_codes, const TensorList& critic,
    const std::vector<int64_t>& critic_codes, const TensorList& fields, const TensorList& orders, int64_t batch_size,
    bool by_epoch, bool normalize_advantage, double clip_range, double ent_coef, const Tensor& vf_coef,
    const std::vector<int64_t>& slot_chain, const std::vector<int64_t>& slot_index, TensorList params,
    double max_grad_norm, TensorList exp_avgs, TensorList exp_avg_sqs, TensorList steps, Tensor one, double lr,
    double beta1, double beta2, double eps) {
  at::NoGradGuard no_grad;
  PPOSetup ppo{normalize_advantage, clip_range, ent_coef, vf_coef, slot_chain, slot_index, max_grad_norm};
  Adam adam{std::move(exp_avgs), std::move(exp_avg_sqs), std::move(steps), one, lr, beta1, beta2, eps};
  Chain actor_chain{actor, actor_codes}, critic_chain{critic, critic_codes};
  const int64_t n = fields[0].size(0);
  std::vector<TensorList> terms;
  TensorList norms;
  for (const Tensor& order : orders) {
    TensorList shuffled;
    if (by_epoch) {
      for (const Tensor& f : fields) shuffled.push_back(f.index({order}));
    }
    for (int64_t start = 0; start < n; start += batch_size) {
      const int64_t end = std::min(n, start + batch_size);
      TensorList rows;
      if (by_epoch) {
        for (const Tensor& f : shuffled) rows.push_back(f.slice(0, start, end));
      } else {
        Tensor idx = order.slice(0, start, end);
        for (const Tensor& f : fields) rows.push_back(f.index({idx}));
      }
      auto [t, norm] =
          minibatch(ppo, actor_chain, critic_chain, params, adam, rows[0], rows[1], rows[2], rows[3], rows[4]);
      terms.push_back(std::move(t));
      norms.push_back(norm);
    }
  }
  return {terms, norms};
}

}  // namespace

PYBIND11_MODULE(TORCH_EXTENSION_NAME, m) {
  m.doc() = "rpt's C++ gradient steps: autograd's aten calls for rpt's losses, without Python between them";
  m.def("dqn_update", &dqn_update);
  m.def("all_finite", &all_finite);
  m.def("replay_rows", &replay_rows);
  m.def("ppo_update", &ppo_update);
  m.def("ppo_head", [](const Tensor& raw, const Tensor& actions, const Tensor& old_log_prob, const Tensor& advantages,
                       bool normalize_advantage, double clip_range, double ent_coef) {
    at::NoGradGuard no_grad;
    Head h = ppo_head(raw, actions, old_log_prob, advantages, normalize_advantage, clip_range, ent_coef);
    return TensorList{h.lse,       h.logits, h.log_prob, h.clamped,  h.probs,   h.normalized,
                      h.log_ratio, h.ratio,  h.unclipped, h.clipped, h.grad_raw};
  });
}
