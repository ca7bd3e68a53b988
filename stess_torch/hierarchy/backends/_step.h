// The one-call control step's plan (hierarchy/compiled_step.py builds it from the Python task objects):
// for one batch element, the chain's FK (_chain.h), every level's rows and bounds (the C++ rows of
// _rows.h, the dynamics of tasks/dynamics.py) and the RBF policy of the slot (policies/rbf.py's
// explore), written into the cascade's level buffers; Cascade::step (_cascade.cpp) then solves the
// element there. Each formula is the Python path's with compiled rows, written out per element in the
// same order where that order is known: equal to it to rounding, not promised bit for bit.
//
// Task kinds (one dict each, its "kind" and arrays; compiled_step.py names what they come from):
//   0 joint limits:   e = q, J = I; bounds clamp(gain (q_lim - q), -v_max, v_max)
//   1 clearance:      the spheres' rows of SphereClearance (rows::clearance_element); gain (margin - e), inf
//   2 coordinates:    e = D p, J = D J_p of a link point, driven by the policy: bounds y = pi(x) (equality)
//   3 point on plane: e = n.p - offset, J = n J_p; gain (lo - e), gain (hi - e)
//   4 point position: e = p - target, J = J_p; gain (0 - e)
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include "../../robot/kinematics/_chain.h"
#include "../../robot/kinematics/_rows.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace stess::step {

namespace py = pybind11;
using Doubles = py::array_t<double, py::array::c_style | py::array::forcecast>;
using Longs = py::array_t<long long, py::array::c_style | py::array::forcecast>;
using Bools = py::array_t<bool, py::array::c_style | py::array::forcecast>;

enum TaskKind : int { kJointLimits = 0, kClearance = 1, kCoordinates = 2, kOnPlane = 3, kPosition = 4 };
constexpr double kInf = std::numeric_limits<double>::infinity();

// Array `key` of a task's dict with `size` entries (-1: any), copied.
template <class T, class A>
std::vector<T> take(const py::dict& d, const char* key, py::ssize_t size, const std::string& who) {
  if (!d.contains(key)) throw std::invalid_argument(who + ": no '" + key + "'");
  A a = d[key].cast<A>();
  if (size >= 0 && a.size() != size)
    throw std::invalid_argument(who + ": '" + key + "' has " + std::to_string(a.size()) + " entries, expected " +
                                std::to_string(size));
  return std::vector<T>(a.data(), a.data() + a.size());
}

struct Task {
  int kind = 0;
  std::string name;
  py::ssize_t m = 0;            // rows
  double gain = 0.0;
  std::vector<double> lo, hi;   // joint limits (n each); a plane's interval (1 each)
  std::vector<double> vmax;     // joint limits: velocity limits (n)
  long long frame = -1;         // point tasks: the point's frame and its local coordinates
  double local[3] = {0.0, 0.0, 0.0};
  std::vector<double> dirs;     // coordinates: D (m,3); plane: its normal (3); position: the target (3)
  double offset = 0.0;          // plane
  // clearance
  std::vector<long long> sphere_frame, kinds;
  std::vector<double> sphere_local, radii, params;
  py::ssize_t K = 0;
  bool closest = false;
  double margin = 0.0;

  rows::Spheres spheres() const {
    return rows::Spheres{sphere_frame.data(), sphere_local.data(), radii.data(),
                         static_cast<py::ssize_t>(radii.size()), kinds.data(), params.data(),
                         static_cast<py::ssize_t>(kinds.size()), closest, K};
  }
};

// The policy of the coordinates task: y = softmax(-|x - c_i|^2 / (2 sigma_i^2)) @ (theta + noise on the most
// active kernel's row), x the point's position (state 0) or its coordinates in a plane (state 1).
struct Policy {
  py::ssize_t N = 0, d = 0, D = 0;
  std::vector<double> centers;   // (N,d)
  std::vector<double> inv;       // (N,) exp(-2 log sigma), as rbf.py caches it
  int state = 0;
  double origin[3] = {0, 0, 0}, u[3] = {0, 0, 0}, v[3] = {0, 0, 0};
};

// Per-thread work space.
struct Scratch {
  std::vector<double> z, org, Jp, logits, w, y;
  std::unique_ptr<rows::SphereScratch> spheres;
};

class Plan {
 public:
  Plan(const py::array& offsets, const py::array& parents, const py::array& kinds, const py::array& joints,
       const py::array& axes, const py::array& dof_frame, const py::array& dof_axis, const py::array& revolute,
       const py::array& ancestor, long long ee_frame, const py::array& tcp, const py::list& levels,
       const py::dict& policy)
      : chain_(offsets, parents, kinds, joints, axes), ee_frame_(ee_frame) {
    F_ = chain_.num_frames();
    n_ = chain_.num_joints();
    {   // the joints' tables, checked by rows::Joints and copied
      const rows::Joints j(dof_frame, dof_axis, revolute, ancestor, F_);
      if (j.n != n_) throw std::invalid_argument("argument 'dof_frame': " + std::to_string(j.n) + " joints, the chain " +
                                                 std::to_string(n_));
      dof_frame_.assign(j.frame, j.frame + n_);
      dof_axis_.assign(j.axis, j.axis + 3 * n_);
      revolute_.reset(new bool[n_]);
      ancestor_.reset(new bool[F_ * n_]);
      std::copy(j.revolute, j.revolute + n_, revolute_.get());
      std::copy(j.ancestor, j.ancestor + F_ * n_, ancestor_.get());
    }
    if (ee_frame < 0 || ee_frame >= F_) throw std::invalid_argument("argument 'ee_frame': " + std::to_string(ee_frame));
    {
      Doubles t = py::cast<Doubles>(tcp);
      if (t.size() != 3) throw std::invalid_argument("argument 'tcp': 3 numbers");
      for (int i = 0; i < 3; ++i) tcp_[i] = t.data()[i];
    }
    for (const auto& lvl : levels) {
      std::vector<Task> tasks;
      py::ssize_t m = 0;
      for (const auto& item : lvl.cast<py::list>()) {
        tasks.push_back(task(item.cast<py::dict>()));
        m += tasks.back().m;
      }
      if (tasks.empty()) throw std::invalid_argument("argument 'levels': an empty level");
      levels_.push_back(std::move(tasks));
      rows_.push_back(m);
    }
    if (levels_.empty()) throw std::invalid_argument("argument 'levels': no level");
    int slots = 0;
    for (const auto& lvl : levels_)
      for (const auto& t : lvl) slots += t.kind == kCoordinates;
    if (slots > 1) throw std::invalid_argument("argument 'levels': more than one coordinates task (the policy slot)");
    if (slots != (policy.empty() ? 0 : 1))
      throw std::invalid_argument("argument 'policy': a policy for the coordinates task, none without one");
    if (policy.empty()) return;
    const std::string who = "policy";
    policy_.centers = take<double, Doubles>(policy, "centers", -1, who);
    policy_.N = policy["N"].cast<py::ssize_t>();
    policy_.d = policy["d"].cast<py::ssize_t>();
    policy_.D = policy["D"].cast<py::ssize_t>();
    if (policy_.N < 1 || policy_.d < 1 || static_cast<py::ssize_t>(policy_.centers.size()) != policy_.N * policy_.d)
      throw std::invalid_argument("policy: 'centers' must be (N,d)");
    policy_.inv = take<double, Doubles>(policy, "inv_two_sigma_sq", policy_.N, who);
    policy_.state = policy["state"].cast<int>();
    if (policy_.state == 1) {
      const auto o = take<double, Doubles>(policy, "origin", 3, who), u = take<double, Doubles>(policy, "u", 3, who),
                 v = take<double, Doubles>(policy, "v", 3, who);
      for (int i = 0; i < 3; ++i) policy_.origin[i] = o[i], policy_.u[i] = u[i], policy_.v[i] = v[i];
    }
    if ((policy_.state == 0 && policy_.d != 3) || (policy_.state == 1 && policy_.d != 2) || policy_.state < 0 ||
        policy_.state > 1)
      throw std::invalid_argument("policy: state " + std::to_string(policy_.state) + " with d = " +
                                  std::to_string(policy_.d));
    for (const auto& lvl : levels_)
      for (const auto& t : lvl)
        if (t.kind == kCoordinates && t.m != policy_.D)
          throw std::invalid_argument("task '" + t.name + "': its rows and the policy's outputs differ");
  }

  py::ssize_t n() const { return n_; }
  py::ssize_t num_frames() const { return F_; }
  const std::vector<py::ssize_t>& level_rows() const { return rows_; }
  py::ssize_t n_params() const { return policy_.N * policy_.D; }

  void scratch(Scratch& s) const {
    s.z.assign(3 * n_, 0.0), s.org.assign(3 * n_, 0.0), s.Jp.assign(3 * n_, 0.0);
    s.logits.assign(policy_.N, 0.0), s.w.assign(policy_.N * policy_.D, 0.0), s.y.assign(policy_.D, 0.0);
    py::ssize_t S = 0, M = 0;
    for (const auto& lvl : levels_)
      for (const auto& t : lvl)
        if (t.kind == kClearance) {
          S = std::max<py::ssize_t>(S, t.radii.size());
          M = std::max<py::ssize_t>(M, t.radii.size() * t.kinds.size());
        }
    s.spheres = std::make_unique<rows::SphereScratch>(S, n_, M);
  }

  // Element b: its frames into frames (F,B,4,4), level p's rows into A[p] (B,m_p,n), lo[p], up[p] (B,m_p),
  // the end-effector point into ee (3), the most active kernel and whether the policy's
  // output was not finite (then it is 0, as the roll-out's command makes it). theta, noise: (N*D) rows.
  // false: the frames overflowed.
  bool element(const double* q, py::ssize_t B, py::ssize_t b, double* frames, const std::vector<double*>& A,
               const std::vector<double*>& lo, const std::vector<double*>& up, const double* theta,
               const double* noise, double* ee, long long& active, bool& bad, Scratch& s) const {
    const double* qb = q + b * n_;
    if (!chain_.element(qb, frames, B, b)) return false;
    const rows::Joints joints(dof_frame_.data(), dof_axis_.data(), revolute_.get(), ancestor_.get(), n_);
    rows::point_element(joints, frames, B, b, ee_frame_, tcp_, 1.0, s.z.data(), s.org.data(), ee, nullptr);
    for (size_t p = 0; p < levels_.size(); ++p) {
      const py::ssize_t m = rows_[p];
      double* Ab = A[p] + b * m * n_;
      double* lb = lo[p] + b * m;
      double* ub = up[p] + b * m;
      py::ssize_t r0 = 0;
      for (const Task& t : levels_[p]) {
        task_rows(t, joints, qb, frames, B, b, Ab + r0 * n_, lb + r0, ub + r0, theta, noise, active, bad, s);
        r0 += t.m;
      }
      check(p, m, Ab, lb, ub);
    }
    return true;
  }

 private:
  Task task(const py::dict& d) const {
    Task t;
    t.kind = d["kind"].cast<int>();
    t.name = d["name"].cast<std::string>();
    const std::string who = "task '" + t.name + "'";
    if (t.kind != kCoordinates) t.gain = d["gain"].cast<double>();
    if (t.kind >= kCoordinates && t.kind <= kPosition) {
      t.frame = d["frame"].cast<long long>();
      if (t.frame < 0 || t.frame >= F_) throw std::invalid_argument(who + ": frame " + std::to_string(t.frame));
      const auto l = take<double, Doubles>(d, "local", 3, who);
      for (int i = 0; i < 3; ++i) t.local[i] = l[i];
    }
    switch (t.kind) {
      case kJointLimits:
        t.m = n_;
        t.lo = take<double, Doubles>(d, "q_lower", n_, who);
        t.hi = take<double, Doubles>(d, "q_upper", n_, who);
        t.vmax = take<double, Doubles>(d, "velocity_limit", n_, who);
        break;
      case kClearance: {
        t.sphere_frame = take<long long, Longs>(d, "sphere_frame", -1, who);
        const py::ssize_t S = t.sphere_frame.size();
        t.sphere_local = take<double, Doubles>(d, "sphere_local", 3 * S, who);
        t.radii = take<double, Doubles>(d, "radii", S, who);
        t.kinds = take<long long, Longs>(d, "kinds", -1, who);
        const py::ssize_t O = t.kinds.size();
        t.params = take<double, Doubles>(d, "params", O * rows::kParams, who);
        if (S == 0 || O == 0) throw std::invalid_argument(who + ": no spheres or no obstacles");
        rows::index_range(t.sphere_frame.data(), S, F_, "sphere_frame", "frame");
        for (auto k : t.kinds)
          if (k < rows::kBox || k > rows::kCylinder) throw std::invalid_argument(who + ": obstacle kind " + std::to_string(k));
        const long long K = d["n_closest"].cast<long long>();   // 0: all
        t.closest = K > 0;
        t.K = t.closest ? K : S * O;
        if (t.K > S * O) throw std::invalid_argument(who + ": n_closest beyond the rows");
        t.m = t.K;
        t.margin = d["margin"].cast<double>();
        break;
      }
      case kCoordinates:
        t.dirs = take<double, Doubles>(d, "directions", -1, who);
        t.m = static_cast<py::ssize_t>(t.dirs.size() / 3);
        if (t.m < 1 || static_cast<py::ssize_t>(t.dirs.size()) != 3 * t.m)
          throw std::invalid_argument(who + ": directions must be (k,3)");
        break;
      case kOnPlane:
        t.m = 1;
        t.dirs = take<double, Doubles>(d, "normal", 3, who);
        t.offset = d["offset"].cast<double>();
        t.lo = {d["lower"].cast<double>()};
        t.hi = {d["upper"].cast<double>()};
        break;
      case kPosition:
        t.m = 3;
        t.dirs = take<double, Doubles>(d, "target", 3, who);
        break;
      default:
        throw std::invalid_argument(who + ": kind " + std::to_string(t.kind) + " is not a task kind");
    }
    return t;
  }

  void task_rows(const Task& t, const rows::Joints& joints, const double* qb, const double* frames, py::ssize_t B,
                 py::ssize_t b, double* A, double* lo, double* up, const double* theta, const double* noise,
                 long long& active, bool& bad, Scratch& s) const {
    const py::ssize_t n = n_;
    switch (t.kind) {
      case kJointLimits:
        for (py::ssize_t i = 0; i < n; ++i) {
          for (py::ssize_t j = 0; j < n; ++j) A[i * n + j] = i == j ? 1.0 : 0.0;
          const double vu = t.vmax[i], vl = -vu;
          lo[i] = std::min(std::max(t.gain * (t.lo[i] - qb[i]), vl), vu);   // torch.clamp(x, vl, vu)
          up[i] = std::min(std::max(t.gain * (t.hi[i] - qb[i]), vl), vu);
        }
        return;
      case kClearance: {
        rows::clearance_element(t.spheres(), joints, frames, B, b, *s.spheres, lo, A);   // e into lo first
        for (py::ssize_t k = 0; k < t.K; ++k) {
          const double e = lo[k];
          lo[k] = t.gain * (t.margin - e);
          up[k] = t.gain * (kInf - e);
        }
        return;
      }
      default:
        break;
    }
    double p[3];
    double* Jp = s.Jp.data();   // (3,n)
    rows::point_element(joints, frames, B, b, t.frame, t.local, 1.0, s.z.data(), s.org.data(), p, Jp);
    if (t.kind == kPosition) {
      for (int c = 0; c < 3; ++c) {
        for (py::ssize_t j = 0; j < n; ++j) A[c * n + j] = Jp[c * n + j];
        lo[c] = up[c] = t.gain * (0.0 - (p[c] - t.dirs[c]));
      }
      return;
    }
    if (t.kind == kOnPlane) {
      const double* nv = t.dirs.data();
      const double e = (p[0] * nv[0] + p[1] * nv[1] + p[2] * nv[2]) - t.offset;
      for (py::ssize_t j = 0; j < n; ++j) A[j] = nv[0] * Jp[j] + nv[1] * Jp[n + j] + nv[2] * Jp[2 * n + j];
      lo[0] = t.gain * (t.lo[0] - e);
      up[0] = t.gain * (t.hi[0] - e);
      return;
    }
    // kCoordinates: J = D J_p, bounds the policy's output at the point
    for (py::ssize_t r = 0; r < t.m; ++r) {
      const double* Dr = &t.dirs[3 * r];
      for (py::ssize_t j = 0; j < n; ++j) A[r * n + j] = Dr[0] * Jp[j] + Dr[1] * Jp[n + j] + Dr[2] * Jp[2 * n + j];
    }
    evaluate(p, theta, noise, active, bad, s);
    for (py::ssize_t r = 0; r < t.m; ++r) lo[r] = up[r] = s.y[r];
  }

  // y = pi(x) into s.y, as RBFPolicy.explore computes it.
  void evaluate(const double* p, const double* theta, const double* noise, long long& active, bool& bad,
                Scratch& s) const {
    const Policy& P = policy_;
    double x[3];
    if (P.state == 0) {
      x[0] = p[0], x[1] = p[1], x[2] = p[2];
    } else {   // plane_coordinates: ((p - o).u, (p - o).v)
      const double d[3] = {p[0] - P.origin[0], p[1] - P.origin[1], p[2] - P.origin[2]};
      x[0] = d[0] * P.u[0] + d[1] * P.u[1] + d[2] * P.u[2];
      x[1] = d[0] * P.v[0] + d[1] * P.v[1] + d[2] * P.v[2];
    }
    double* L = s.logits.data();
    py::ssize_t best = 0;
    for (py::ssize_t i = 0; i < P.N; ++i) {
      double sq = 0.0;
      for (py::ssize_t k = 0; k < P.d; ++k) {
        const double diff = x[k] - P.centers[i * P.d + k];
        sq += diff * diff;
      }
      L[i] = -0.5 * sq * P.inv[i];
      if (L[i] > L[best] || (std::isnan(L[i]) && !std::isnan(L[best]))) best = i;   // argmax: first maximum
    }
    active = best;
    const double mx = L[best];
    double sum = 0.0;
    for (py::ssize_t i = 0; i < P.N; ++i) sum += (L[i] = std::exp(L[i] - mx));
    const py::ssize_t D = P.D;
    bool finite = true;
    for (py::ssize_t k = 0; k < D; ++k) {
      double y = 0.0;
      for (py::ssize_t i = 0; i < P.N; ++i) {
        double w = theta[i * D + k];
        if (noise) w = w + (i == best ? 1.0 : 0.0) * noise[i * D + k];
        y += (L[i] / sum) * w;
      }
      s.y[k] = y;
      finite = finite && std::isfinite(y);
    }
    bad = !finite;
    if (bad) std::fill(s.y.begin(), s.y.end(), 0.0);   // 0 keeps the cascade solvable; the roll-out stops the row
  }

  // The checks Level makes (level.py): finite rows, bounds neither NaN nor unsatisfiable.
  void check(size_t p, py::ssize_t m, const double* A, const double* lo, const double* up) const {
    for (py::ssize_t i = 0; i < m * n_; ++i)
      if (!std::isfinite(A[i])) throw std::invalid_argument("Level '" + name(p) + "': argument 'A' has a non-finite entry");
    for (py::ssize_t i = 0; i < m; ++i)
      if (std::isnan(lo[i]) || std::isnan(up[i]) || lo[i] > up[i] || lo[i] == kInf || up[i] == -kInf)
        throw std::invalid_argument("Level '" + name(p) + "': row " + std::to_string(i) + " has a bad bound");
  }

  // Level p's name as stack_level gives it (its tasks' names joined by "+"): for messages only.
  std::string name(size_t p) const {
    std::string names;
    for (const Task& t : levels_[p]) names += (names.empty() ? "" : "+") + t.name;
    return names;
  }

  chain::Chain chain_;
  py::ssize_t F_ = 0, n_ = 0;
  long long ee_frame_;
  double tcp_[3] = {0.0, 0.0, 0.0};
  std::vector<long long> dof_frame_;
  std::vector<double> dof_axis_;
  std::unique_ptr<bool[]> revolute_, ancestor_;
  std::vector<std::vector<Task>> levels_;
  std::vector<py::ssize_t> rows_;
  Policy policy_;
};

}  // namespace stess::step
