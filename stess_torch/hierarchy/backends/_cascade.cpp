// The eq. 5 cascade of backends/base.py with the QPs of proxsuite_backend.py, element by
// element in C++ (ProxsuiteBackend(compiled=True); Python side: compiled_cascade.py).
//
// Per batch element and level it does what the Python loop does (base.py's module doc):
// the exact skip rule, the widening of the frozen intervals, the pinned frozen equality
// rows replaced by their null space (SVD, same rank rule), the checked active-set guesses
// of an equality level, else a dense ProxQP kept per (element, level), warm-started only
// from the previous control step's answer (penalties reset when mu_in ran small), the
// complementarity check, one cold retry, and the polish (exact KKT point at the
// identified active set, checked). The slack of a level is w = A q - clip(A q, l, u).
//
// Where it differs from the Python loop:
// * a loop over elements (no packing of elements with equal patterns, no BatchQP; every QP
//   is its own primal-dual one); from parallel_min elements on it is split over
//   T = min(num_threads, B) std::threads, thread t taking elements [t*B/T, (t+1)*B/T);
//   below parallel_min it runs on the calling thread alone;
// * frozen rows with two infinite bounds (pinned rows, inactive rows) are left out of the
//   QP instead of being passed with +-inf bounds;
// * the guesses run at any batch size (Python: from guess_min_batch elements on);
// * SVD and linear solves are Eigen's, not LAPACK's: the same answers to rounding;
// * anything it cannot answer with a checked point (a QP still failed after the cold
//   retry, a polish whose checks fail, a non-finite answer) is *not* answered: the element
//   is flagged and the Python backend re-solves the whole element (certify, DAQP,
//   SolverError live there).
//
// Threads and determinism: an element only reads its own rows and the state of its own
// slots (slots_[p*B+b]: QP, warm start, last active set), and writes its own outputs and
// slots; counters go to a per-thread Counters summed after the join. So each element runs
// the same operations on the same data whatever thread runs it, and the answers, iteration
// counts and counters do not depend on the thread count (tests/test_cascade_compiled.py
// compares them bit for bit). An exception in a thread is rethrown after the join.
//
// Cascade::step is the whole control step of a StepPlan (_step.h, hierarchy/compiled_step.py) in one call:
// per element the FK, the levels' rows and bounds and the policy, then the same element() on the same
// slots, so it shares this cascade's warm starts, counters and threads with solve().
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <Eigen/Dense>
#include <proxsuite/proxqp/dense/dense.hpp>

#include "_step.h"

#include <algorithm>
#include <cmath>
#include <exception>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <system_error>
#include <thread>
#include <tuple>
#include <utility>
#include <vector>

namespace py = pybind11;
namespace pq = proxsuite::proxqp;

using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;
using Arr = py::array_t<double, py::array::c_style | py::array::forcecast>;
using QP = pq::dense::QP<double>;

namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();
constexpr double kYMin = 1e-12;       // a multiplier above this marks a held row (polish)
constexpr double kPolishRowTol = 1e-6; // ... if its row is this close to the bound (relative above 1)
constexpr double kActiveTol = 1e-9;   // |F z - bound| of a row remembered as binding (next guess)
constexpr double kMuInSmall = 1e-5;   // a warm start from mu_in below this restarts the penalties

// ProxQP settings the Python backend may override (DEFAULT_SETTINGS and a few more).
struct Settings {
  double eps_abs = 1e-11, eps_rel = 0.0, eps_duality_gap_abs = 1e-11, eps_duality_gap_rel = 0.0;
  double eps_primal_inf = 1e-15, eps_dual_inf = 1e-4;
  double default_rho = 1e-6, default_mu_eq = 1e-3, default_mu_in = 1e-1;
  bool check_duality_gap = true;
  long max_iter = 500, max_iter_in = 1500;

  void apply(QP& qp, bool warm) const {
    auto& s = qp.settings;
    s.eps_abs = eps_abs;
    s.eps_rel = eps_rel;
    s.check_duality_gap = check_duality_gap;
    s.eps_duality_gap_abs = eps_duality_gap_abs;
    s.eps_duality_gap_rel = eps_duality_gap_rel;
    s.eps_primal_inf = eps_primal_inf;
    s.eps_dual_inf = eps_dual_inf;
    s.default_rho = default_rho;
    s.default_mu_eq = default_mu_eq;
    s.default_mu_in = default_mu_in;
    s.max_iter = max_iter;
    s.max_iter_in = max_iter_in;
    s.initial_guess = warm ? pq::InitialGuessStatus::WARM_START_WITH_PREVIOUS_RESULT
                           : pq::InitialGuessStatus::NO_INITIAL_GUESS;
  }
};

// What one (element, level) keeps between calls.
struct Slot {
  std::unique_ptr<QP> qp;
  std::vector<int> sig;   // shape of the QP: a change builds a new one
  long solved_at = -1;    // call counter when its QP last ran (warm starts only from the last call)
  std::vector<char> at_lo, at_hi;  // frozen rows (level's frozen index) at a bound in the last answer
};

// What the per-element code counts. Each thread adds to its own copy (no shared writes),
// summed after the join: the totals do not depend on the thread count. alignas: one cache
// line each, so threads do not slow each other down writing theirs.
struct alignas(64) Counters {
  long retries = 0, polish_misses = 0, flagged = 0, qp_solves = 0, guessed = 0;
};

// One level for one element in the reduced variable z (dim r), q = q_prev + N z.
struct Reduced {
  int r = 0;
  Mat F;                   // kept frozen rows (f x r)
  Vec fl, fh;              // their widened, shifted bounds
  std::vector<int> frow;   // index of each kept row among the level's frozen rows
  Mat M;                   // this level's rows (m x r)
  Vec ml, mh;              // their shifted bounds
  std::vector<char> eq, act;
  Vec c;                   // linear cost damping * N^T q_prev
};

bool within(const Vec& v, const Vec& lo, const Vec& hi) {
  for (Eigen::Index i = 0; i < v.size(); ++i)
    if (!(v[i] >= lo[i] && v[i] <= hi[i])) return false;   // NaN fails
  return true;
}

// The KKT point of min 1/2 x'Hx + g'x with the rows S of C held at b, and whether it is the
// optimum of the whole problem: residual (stationarity + held rows) <= tol, the other rows
// within [lo, hi], multipliers with their bound's sign (>= 0 at hi, <= 0 at lo).
bool held_set_optimum(const Mat& H, const Vec& g, const Mat& C, const Vec& lo, const Vec& hi,
                      const std::vector<int>& S, const std::vector<char>& up, double tol, Vec& x) {
  const int n = static_cast<int>(H.rows()), s = static_cast<int>(S.size());
  Mat K = Mat::Zero(n + s, n + s);
  Vec rhs(n + s);
  K.topLeftCorner(n, n) = H;
  rhs.head(n) = -g;
  for (int j = 0; j < s; ++j) {
    K.block(0, n + j, n, 1) = C.row(S[j]).transpose();
    K.block(n + j, 0, 1, n) = C.row(S[j]);
    rhs[n + j] = up[j] ? hi[S[j]] : lo[S[j]];
  }
  Vec sol = K.partialPivLu().solve(rhs);   // singular K (dependent held rows): the residual fails
  double res = (K * sol - rhs).cwiseAbs().maxCoeff();
  if (!(res <= tol)) return false;
  x = sol.head(n);
  Vec v = C * x;
  for (int j = 0; j < s; ++j) v[S[j]] = rhs[n + j];   // held rows: checked by the residual
  if (!within(v, lo, hi)) return false;
  for (int j = 0; j < s; ++j)
    if (!((up[j] ? sol[n + j] : -sol[n + j]) >= 0)) return false;
  return true;
}

class Cascade {
 public:
  Cascade(double damping, bool skip_satisfied, double rank_tol, bool guess_active_set, bool warm_start,
          bool polish, double kkt_tol, double complementarity_tol, const py::dict& settings, int num_threads,
          int parallel_min)
      : damping_(damping), skip_(skip_satisfied), rank_tol_(rank_tol), guess_(guess_active_set),
        warm_(warm_start), polish_(polish), kkt_tol_(kkt_tol), comp_tol_(complementarity_tol),
        threads_(num_threads), parallel_min_(parallel_min) {
    if (num_threads < 1) throw std::invalid_argument("num_threads must be >= 1, got " + std::to_string(num_threads));
    if (parallel_min < 1)
      throw std::invalid_argument("parallel_min must be >= 1, got " + std::to_string(parallel_min));
    for (auto item : settings) {
      std::string k = py::str(item.first);
      py::handle v = item.second;
      if (k == "eps_abs") set_.eps_abs = v.cast<double>();
      else if (k == "eps_rel") set_.eps_rel = v.cast<double>();
      else if (k == "eps_duality_gap_abs") set_.eps_duality_gap_abs = v.cast<double>();
      else if (k == "eps_duality_gap_rel") set_.eps_duality_gap_rel = v.cast<double>();
      else if (k == "eps_primal_inf") set_.eps_primal_inf = v.cast<double>();
      else if (k == "eps_dual_inf") set_.eps_dual_inf = v.cast<double>();
      else if (k == "default_rho") set_.default_rho = v.cast<double>();
      else if (k == "default_mu_eq") set_.default_mu_eq = v.cast<double>();
      else if (k == "default_mu_in") set_.default_mu_in = v.cast<double>();
      else if (k == "check_duality_gap") set_.check_duality_gap = v.cast<bool>();
      else if (k == "max_iter") set_.max_iter = v.cast<long>();
      else if (k == "max_iter_in") set_.max_iter_in = v.cast<long>();
      else throw std::invalid_argument("compiled cascade: setting '" + k + "' is not supported");
    }
  }

  void reset() {
    slots_.clear();
    B_ = P_ = -1;
  }

  // As[p] (B,m_p,n), los[p]/ups[p] (B,m_p) -> (q (B,n), slacks [(B,m_p)], solved (P,B), iters (P,B),
  // flagged (B,), level q (P,B,n) or None).
  py::tuple solve(const std::vector<Arr>& As, const std::vector<Arr>& los, const std::vector<Arr>& ups,
                  bool record) {
    const int P = static_cast<int>(As.size());
    if (P == 0) throw std::invalid_argument("argument 'As': need at least one level");
    if (static_cast<int>(los.size()) != P || static_cast<int>(ups.size()) != P)
      throw std::invalid_argument("arguments 'los'/'ups': need one array per level like 'As'");
    if (As[0].ndim() != 3) throw std::invalid_argument("level 0: argument 'A' must be (B,m,n)");
    const int B = static_cast<int>(As[0].shape(0)), n = static_cast<int>(As[0].shape(2));
    std::vector<int> offs{0};
    for (int p = 0; p < P; ++p) {
      const std::string lvl = "level " + std::to_string(p) + ": argument ";
      if (As[p].ndim() != 3 || As[p].shape(0) != B || As[p].shape(2) != n)
        throw std::invalid_argument(lvl + "'A' must be (B,m,n) with B=" + std::to_string(B) +
                                    ", n=" + std::to_string(n) + " like level 0");
      const auto m = As[p].shape(1);
      if (los[p].ndim() != 2 || los[p].shape(0) != B || los[p].shape(1) != m)
        throw std::invalid_argument(lvl + "'lower' must be (B,m) like its A");
      if (ups[p].ndim() != 2 || ups[p].shape(0) != B || ups[p].shape(1) != m)
        throw std::invalid_argument(lvl + "'upper' must be (B,m) like its A");
      const double* a = As[p].data();
      for (py::ssize_t i = 0; i < As[p].size(); ++i)
        if (!std::isfinite(a[i])) throw std::invalid_argument(lvl + "'A' has a non-finite entry");
      const double *l = los[p].data(), *u = ups[p].data();
      for (py::ssize_t i = 0; i < los[p].size(); ++i) {
        if (std::isnan(l[i])) throw std::invalid_argument(lvl + "'lower' is NaN");
        if (std::isnan(u[i])) throw std::invalid_argument(lvl + "'upper' is NaN");
        if (l[i] > u[i] || l[i] == kInf || u[i] == -kInf)
          throw std::invalid_argument(lvl + "'lower'/'upper': an unsatisfiable bound");
      }
      offs.push_back(offs.back() + static_cast<int>(m));
    }
    begin(B, P, n, offs);

    py::array_t<double> q_out({B, n});
    std::vector<py::array_t<double>> w_out;
    for (int p = 0; p < P; ++p) w_out.emplace_back(std::vector<py::ssize_t>{B, offs[p + 1] - offs[p]});
    py::array_t<bool> solved({P, B});
    py::array_t<long long> iters({P, B});
    py::array_t<bool> flagged({B});
    py::array_t<double> level_q(record ? std::vector<py::ssize_t>{P, B, n} : std::vector<py::ssize_t>{0});
    // Raw pointers, then the work without the GIL.
    std::vector<const double*> a(P), l(P), u(P);
    std::vector<double*> w(P);
    for (int p = 0; p < P; ++p) {
      a[p] = As[p].data(), l[p] = los[p].data(), u[p] = ups[p].data();
      w[p] = w_out[p].mutable_data();
    }
    double* q = q_out.mutable_data();
    bool* sv = solved.mutable_data();
    long long* it = iters.mutable_data();
    bool* fl = flagged.mutable_data();
    double* lq = record ? level_q.mutable_data() : nullptr;
    for_elements(B, [&](int b, Counters& cnt, int) {
      fl[b] = !element(b, a, l, u, q + static_cast<size_t>(b) * n, w, sv, it, lq, cnt);
      if (fl[b]) ++cnt.flagged;
    });
    py::list slacks;
    for (auto& x : w_out) slacks.append(x);
    return py::make_tuple(q_out, slacks, solved, iters, flagged, record ? py::object(level_q) : py::none());
  }

  // The whole control step of a Plan (_step.h) at q (B,n) in one call: per element the FK, every level's
  // rows and bounds, the policy, then the cascade as solve() runs it (same slots, warm starts, counters).
  // theta, noise: (1 or B, N*D) policy weights and exploration noise (noise: None for none). Returns
  // (q (B,n), slacks, solved (P,B), iters (P,B), flagged (B,), frames (F,B,4,4), As, los, ups, ee (B,3),
  // active (B,), bad (B,)): the levels as solve() takes them, for the Python re-solve of flagged elements.
  py::tuple step(const stess::step::Plan& plan, const py::array& q_a, const py::array& theta_a,
                 const py::object& noise_o) {
    const py::ssize_t n = plan.n(), Pn = plan.n_params();
    std::vector<py::ssize_t> sq{-1, n};
    const double* qin = stess::checked<double>(q_a, "q", 'f', sq, "(B,n)");
    const int B = static_cast<int>(sq[0]);
    if (B < 1) throw std::invalid_argument("argument 'q': no batch element");
    for (py::ssize_t i = 0; i < B * n; ++i)
      if (!std::isfinite(qin[i]))
        throw std::invalid_argument("argument 'q': entry (" + std::to_string(i / n) + ", " + std::to_string(i % n) +
                                    ") is not finite: joint values must be finite");
    auto rows_of = [&](const py::array& a, const char* name) {
      std::vector<py::ssize_t> s{-1, Pn};
      const double* d = stess::checked<double>(a, name, 'f', s, "(1 or B, N*D)");
      if (s[0] != 1 && s[0] != B) throw std::invalid_argument(std::string("argument '") + name + "': 1 or B rows");
      return std::make_pair(d, s[0] == 1 ? py::ssize_t{0} : Pn);
    };
    const auto [theta, theta_step] = rows_of(theta_a, "theta");
    const double* noise = nullptr;
    py::ssize_t noise_step = 0;
    if (!noise_o.is_none()) std::tie(noise, noise_step) = rows_of(noise_o.cast<py::array>(), "noise");
    const auto& mrows = plan.level_rows();
    const int P = static_cast<int>(mrows.size());
    std::vector<int> offs{0};
    for (auto m : mrows) offs.push_back(offs.back() + static_cast<int>(m));
    begin(B, P, static_cast<int>(n), offs);

    const py::ssize_t F = plan.num_frames();
    py::array_t<double> frames_out({F, py::ssize_t{B}, py::ssize_t{4}, py::ssize_t{4}});
    py::list As, los, ups, slacks;
    std::vector<const double*> a(P), l(P), u(P);
    std::vector<double*> A(P), lo(P), up(P), w(P);
    for (int p = 0; p < P; ++p) {
      py::array_t<double> Ap({py::ssize_t{B}, mrows[p], n}), lp({py::ssize_t{B}, mrows[p]}),
          up_({py::ssize_t{B}, mrows[p]}), wp({py::ssize_t{B}, mrows[p]});
      A[p] = Ap.mutable_data(), lo[p] = lp.mutable_data(), up[p] = up_.mutable_data(), w[p] = wp.mutable_data();
      a[p] = A[p], l[p] = lo[p], u[p] = up[p];
      As.append(Ap), los.append(lp), ups.append(up_), slacks.append(wp);
    }
    py::array_t<double> q_out({py::ssize_t{B}, n}), ee_out({py::ssize_t{B}, py::ssize_t{3}});
    py::array_t<bool> solved({P, B}), flagged({B}), bad_out({B});
    py::array_t<long long> iters({P, B}), active_out({B});
    double *q = q_out.mutable_data(), *frames = frames_out.mutable_data(), *ee = ee_out.mutable_data();
    bool *sv = solved.mutable_data(), *fl = flagged.mutable_data(), *bad = bad_out.mutable_data();
    long long *it = iters.mutable_data(), *act = active_out.mutable_data();
    std::vector<stess::step::Scratch> scratch(threads_for(B));   // one work space a chunk
    for (auto& s : scratch) plan.scratch(s);
    for_elements(B, [&](int b, Counters& cnt, int t) {
      stess::step::Scratch& s = scratch[t];
      if (!plan.element(qin, B, b, frames, A, lo, up, theta + b * theta_step, noise ? noise + b * noise_step : nullptr,
                        ee + 3 * b, act[b], bad[b], s))
        throw std::invalid_argument("argument 'q': the frames of batch element " + std::to_string(b) +
                                    " overflow (a prismatic joint's value too large to place its links)");
      fl[b] = !element(b, a, l, u, q + static_cast<size_t>(b) * n, w, sv, it, nullptr, cnt);
      if (fl[b]) ++cnt.flagged;
    });
    return py::make_tuple(q_out, slacks, solved, iters, flagged, frames_out, As, los, ups, ee_out, active_out,
                          bad_out);
  }

  long retries = 0;        // answers that needed a cold retry (failed or not complementary)
  long polish_misses = 0;  // answers whose active set failed the checks (element flagged)
  long flagged_ = 0;       // elements handed back to Python
  long qp_solves = 0;      // ProxQP solves (retries included)
  long guessed = 0;        // QPs saved by a checked guess

 private:
  void begin(int B, int P, int n, const std::vector<int>& offs) {
    if (B != B_ || P != P_ || n != n_ || offs != offs_) {   // another problem size: start over
      slots_.clear();
      slots_.resize(static_cast<size_t>(B) * P);
      B_ = B, P_ = P, n_ = n, offs_ = offs;
    }
    ++solves_;
  }

  // Threads for a batch of B: T = min(num_threads, B) from parallel_min elements on, else 1.
  int threads_for(int B) const { return B >= parallel_min_ ? std::min(threads_, B) : 1; }

  // fn(b, counters, t) for every element b < B, t the chunk it runs in (< threads_for(B)). Elements are
  // independent: each reads its own rows and writes its own outputs and slots (slots_[p*B+b]: QP, warm start, guess). From parallel_min elements on, T
  // threads take fixed contiguous chunks; each element runs the same code on the same state whatever T
  // is, so the answers (and the counters' totals) do not depend on the thread count. Runs without the GIL.
  template <class Fn>
  void for_elements(int B, Fn&& fn) {
    const int T = threads_for(B);
    std::vector<Counters> cnt(T);
    std::vector<std::exception_ptr> err(T);
    auto chunk = [&](int t) {
      const int b0 = static_cast<int>(static_cast<long long>(B) * t / T);
      const int b1 = static_cast<int>(static_cast<long long>(B) * (t + 1) / T);
      try {
        for (int b = b0; b < b1; ++b) fn(b, cnt[t], t);
      } catch (...) {   // leaving a thread it would std::terminate: rethrown below, after the join
        err[t] = std::current_exception();
      }
    };
    {
      py::gil_scoped_release nogil;
      if (T == 1) {
        chunk(0);   // below parallel_min: no thread at all
      } else {
        std::vector<std::thread> pool;
        pool.reserve(T - 1);
        std::vector<int> here{0};   // this thread takes chunk 0, and any whose thread would not start
        for (int t = 1; t < T; ++t) {
          try {
            pool.emplace_back(chunk, t);
          } catch (const std::system_error&) {
            here.push_back(t);
          }
        }
        for (int t : here) chunk(t);
        for (auto& th : pool) th.join();
      }
    }
    for (const auto& c : cnt) add(c);   // what was counted before an exception stays counted
    // The lowest chunk's exception is that of the first failing element, the one the
    // sequential loop stops at.
    for (const auto& e : err)
      if (e) std::rethrow_exception(e);
  }

  void add(const Counters& c) {
    retries += c.retries;
    polish_misses += c.polish_misses;
    flagged_ += c.flagged;
    qp_solves += c.qp_solves;
    guessed += c.guessed;
  }

  // The cascade of element b; false when a level could not be answered with a checked point.
  bool element(int b, const std::vector<const double*>& a, const std::vector<const double*>& l,
               const std::vector<const double*>& u, double* q_out, const std::vector<double*>& w_out,
               bool* solved, long long* iters, double* level_q, Counters& cnt) {
    const int P = P_, n = n_, R = offs_.back();
    Mat C(R, n);
    Vec LO(R), UP(R);
    for (int p = 0; p < P; ++p) {
      const int m = offs_[p + 1] - offs_[p];
      for (int i = 0; i < m; ++i) {
        const int row = offs_[p] + i;
        for (int j = 0; j < n; ++j) C(row, j) = a[p][(static_cast<size_t>(b) * m + i) * n + j];
        LO[row] = l[p][static_cast<size_t>(b) * m + i];
        UP[row] = u[p][static_cast<size_t>(b) * m + i];
      }
    }
    Vec FLO = LO, FHI = UP;   // frozen intervals lower + w*, upper + w*
    Vec q = Vec::Zero(n);
    for (int p = 0; p < P; ++p) {
      const int o = offs_[p], m = offs_[p + 1] - o;
      const size_t pb = static_cast<size_t>(p) * B_ + b;
      Vec v = C.middleRows(o, m) * q;
      Vec w = v - v.cwiseMax(LO.segment(o, m)).cwiseMin(UP.segment(o, m));
      bool need = false;
      for (int i = 0; i < m; ++i)
        need |= skip_ ? w[i] != 0.0 : (LO[o + i] > -kInf || UP[o + i] < kInf);
      long long its = 0;
      if (need) {
        if (!level(b, p, C, LO, UP, FLO, FHI, q, its, cnt)) {
          slots_[pb].qp.reset();   // the next call builds this QP anew
          return false;
        }
        v = C.middleRows(o, m) * q;
        w = v - v.cwiseMax(LO.segment(o, m)).cwiseMin(UP.segment(o, m));
        FLO.segment(o, m) = LO.segment(o, m) + w;
        FHI.segment(o, m) = UP.segment(o, m) + w;
      }
      solved[pb] = need;
      iters[pb] = its;
      for (int i = 0; i < m; ++i) w_out[p][static_cast<size_t>(b) * m + i] = w[i];
      if (level_q)
        for (int j = 0; j < n; ++j) level_q[pb * n + j] = q[j];
    }
    for (int j = 0; j < n; ++j) q_out[j] = q[j];
    return true;
  }

  // Level p: q <- its answer; false when none could be checked.
  bool level(int b, int p, const Mat& C, const Vec& LO, const Vec& UP, const Vec& FLO, const Vec& FHI,
             Vec& q, long long& its, Counters& cnt) {
    const int o = offs_[p], m = offs_[p + 1] - o, n = n_;
    Vec v = C.topRows(o + m) * q;
    // z = q - q_prev: bounds shifted by the current row values; frozen ones widened to contain them.
    Vec lo = FLO.head(o + m) - v, hi = FHI.head(o + m) - v;
    std::vector<int> pinned;
    for (int i = 0; i < o; ++i) {
      lo[i] = std::min(lo[i], 0.0);
      hi[i] = std::max(hi[i], 0.0);
      if (LO[i] == UP[i]) pinned.push_back(i);
    }
    Mat N;   // orthonormal null space of the pinned rows (empty: none pinned, N = I)
    if (!pinned.empty()) {
      Mat Pm(pinned.size(), n);
      for (size_t k = 0; k < pinned.size(); ++k) Pm.row(k) = C.row(pinned[k]);
      Eigen::JacobiSVD<Mat> svd(Pm, Eigen::ComputeFullV);
      const Vec& S = svd.singularValues();
      const double smax = S.size() ? S[0] : 0.0;
      int rank = 0;
      for (Eigen::Index k = 0; k < S.size(); ++k) rank += S[k] > rank_tol_ * std::max(smax, 1.0);
      if (rank == n) return true;   // fully pinned: q = q_prev
      N = svd.matrixV().rightCols(n - rank);
      for (int i : pinned) lo[i] = -kInf, hi[i] = kInf;   // they keep their values in the null space
    }
    Reduced red;
    red.r = pinned.empty() ? n : static_cast<int>(N.cols());
    Mat Cz = pinned.empty() ? Mat(C.topRows(o + m)) : Mat(C.topRows(o + m) * N);
    red.c = pinned.empty() ? Vec(damping_ * q) : Vec(damping_ * (N.transpose() * q));
    for (int i = 0; i < o; ++i)
      if (lo[i] > -kInf || hi[i] < kInf) red.frow.push_back(i);   // rows with no bound left out
    const int f = static_cast<int>(red.frow.size());
    red.F.resize(f, red.r);
    red.fl.resize(f);
    red.fh.resize(f);
    for (int k = 0; k < f; ++k) {
      red.F.row(k) = Cz.row(red.frow[k]);
      red.fl[k] = lo[red.frow[k]];
      red.fh[k] = hi[red.frow[k]];
    }
    red.M = Cz.bottomRows(m);
    red.ml = lo.tail(m);
    red.mh = hi.tail(m);
    red.eq.resize(m);
    red.act.resize(m);
    for (int i = 0; i < m; ++i) {
      red.eq[i] = LO[o + i] == UP[o + i];
      red.act[i] = LO[o + i] > -kInf || UP[o + i] < kInf;
    }
    Vec z;
    if (!reduced(slots_[static_cast<size_t>(p) * B_ + b], o, red, z, its, cnt)) return false;
    if (!z.allFinite()) return false;
    q += pinned.empty() ? z : Vec(N * z);
    return true;
  }

  // The reduced level: a checked guess where one holds, else the QP.
  bool reduced(Slot& slot, int o, const Reduced& red, Vec& z, long long& its, Counters& cnt) {
    const int r = red.r, f = static_cast<int>(red.F.rows()), m = static_cast<int>(red.M.rows());
    // Equality rows go into the cost: H = damping I + Me'Me, g = c - Me'be.
    Mat H = damping_ * Mat::Identity(r, r);
    Vec g = red.c;
    std::vector<int> ineq;
    for (int i = 0; i < m; ++i) {
      if (red.eq[i]) {
        H.noalias() += red.M.row(i).transpose() * red.M.row(i);
        g.noalias() -= red.M.row(i).transpose() * red.ml[i];
      } else if (red.act[i]) {
        ineq.push_back(i);
      }
    }
    if (slot.at_lo.size() != static_cast<size_t>(o)) slot.at_lo.assign(o, 0), slot.at_hi.assign(o, 0);
    bool done = false;
    if (guess_ && ineq.empty()) done = guess(slot, red, H, g, z);
    if (done) {
      ++cnt.guessed;
    } else if (!qp(slot, red, H, g, ineq, z, its, cnt)) {
      return false;
    }
    // The next call's guess: the frozen rows at a bound in this answer.
    std::fill(slot.at_lo.begin(), slot.at_lo.end(), 0);
    std::fill(slot.at_hi.begin(), slot.at_hi.end(), 0);
    Vec v = red.F * z;
    for (int k = 0; k < f; ++k) {
      const double lo = red.fl[k], hi = red.fh[k];
      slot.at_lo[red.frow[k]] = std::isfinite(lo) && std::abs(v[k] - lo) <= kActiveTol * std::max(1.0, std::abs(lo));
      slot.at_hi[red.frow[k]] = std::isfinite(hi) && std::abs(v[k] - hi) <= kActiveTol * std::max(1.0, std::abs(hi));
    }
    return true;
  }

  // An equality level: no frozen row binding, then the rows that bound in the last answer.
  bool guess(const Slot& slot, const Reduced& red, const Mat& H, const Vec& g, Vec& z) {
    z = -H.llt().solve(g);
    if (within(red.F * z, red.fl, red.fh)) return true;
    std::vector<int> S;
    std::vector<char> up;
    for (int k = 0; k < static_cast<int>(red.frow.size()); ++k) {
      const bool lo = slot.at_lo[red.frow[k]], hi = slot.at_hi[red.frow[k]];
      if (lo && hi) return false;
      if (lo || hi) S.push_back(k), up.push_back(hi);
    }
    if (S.empty()) return false;
    Vec x;
    if (!held_set_optimum(H, g, red.F, red.fl, red.fh, S, up, kkt_tol_, x)) return false;
    z = x;
    return true;
  }

  // The level's ProxQP in x = (z, w_I): min 1/2 x'diag(H, I)x + (g, 0)'x,
  // [fl; ml_I] <= [[F, 0], [M_I, -I]] x <= [fh; mh_I].
  bool qp(Slot& slot, const Reduced& red, const Mat& Hz, const Vec& gz, const std::vector<int>& ineq,
          Vec& z, long long& its, Counters& cnt) {
    const int r = red.r, f = static_cast<int>(red.F.rows()), mi = static_cast<int>(ineq.size());
    const int nv = r + mi, nc = f + mi;
    Mat H = Mat::Identity(nv, nv);
    H.topLeftCorner(r, r) = Hz;
    Vec g = Vec::Zero(nv);
    g.head(r) = gz;
    Mat Cq = Mat::Zero(nc, nv);
    Vec cl(nc), cu(nc);
    Cq.topLeftCorner(f, r) = red.F;
    cl.head(f) = red.fl;
    cu.head(f) = red.fh;
    for (int k = 0; k < mi; ++k) {
      Cq.block(f + k, 0, 1, r) = red.M.row(ineq[k]);
      Cq(f + k, r + k) = -1.0;
      cl[f + k] = red.ml[ineq[k]];
      cu[f + k] = red.mh[ineq[k]];
    }
    std::vector<int> sig{r, nv, nc};
    sig.insert(sig.end(), red.frow.begin(), red.frow.end());
    sig.push_back(-1);
    for (size_t i = 0; i < red.eq.size(); ++i) sig.push_back(red.eq[i] ? 1 : (red.act[i] ? 2 : 0));

    bool cold = true;
    if (!slot.qp || slot.sig != sig) {
      slot.qp = std::make_unique<QP>(nv, 0, nc, false, pq::HessianType::Dense, pq::DenseBackend::PrimalDualLDLT);
      slot.sig = sig;
      init_cold(*slot.qp, H, g, Cq, cl, cu);
    } else if (warm_ && slot.solved_at == solves_ - 1) {
      cold = false;
      QP& qp = *slot.qp;
      if (qp.results.info.mu_in <= kMuInSmall)   // x, y, z warm; the penalties from their defaults
        qp.update(H, g, proxsuite::nullopt, proxsuite::nullopt, Cq, cl, cu, false, proxsuite::nullopt,
                  set_.default_mu_eq, set_.default_mu_in);
      else
        qp.update(H, g, proxsuite::nullopt, proxsuite::nullopt, Cq, cl, cu);
    } else {   // an older answer is a poor start (proxsuite_backend.py): cold
      init_cold(*slot.qp, H, g, Cq, cl, cu);
    }
    slot.solved_at = solves_;
    QP& qp = *slot.qp;
    qp.solve();
    ++cnt.qp_solves;
    bool ok = answered(qp, Cq, cl, cu);
    if (!ok) {
      ++cnt.retries;
      if (!cold) {   // a warm start failed: once more from cold
        init_cold(qp, H, g, Cq, cl, cu);
        qp.solve();
        ++cnt.qp_solves;
        ok = answered(qp, Cq, cl, cu);
      }
    }
    set_.apply(qp, warm_);   // warm starts again from the next call on
    its = qp.results.info.iter;
    if (!ok) return false;
    if (!polish_) {
      z = qp.results.x.head(r);
      return true;
    }
    Vec x;
    if (!polish(H, g, Cq, cl, cu, qp.results.x, qp.results.z, x)) {
      ++cnt.polish_misses;
      return false;
    }
    z = x.head(r);
    return true;
  }

  void init_cold(QP& qp, const Mat& H, const Vec& g, const Mat& C, const Vec& l, const Vec& u) {
    set_.apply(qp, false);
    qp.init(H, g, proxsuite::nullopt, proxsuite::nullopt, C, l, u);
  }

  // Solved, and every multiplier belongs to a bound its row is at (capped distance x |y|).
  bool answered(const QP& qp, const Mat& C, const Vec& l, const Vec& u) const {
    if (qp.results.info.status != pq::QPSolverOutput::PROXQP_SOLVED) return false;
    const Vec& x = qp.results.x;
    const Vec& y = qp.results.z;
    if (!x.allFinite()) return false;
    Vec v = C * x;
    for (Eigen::Index i = 0; i < y.size(); ++i) {
      const double gap = y[i] > 0 ? u[i] - v[i] : v[i] - l[i];
      const double e = std::abs(y[i]) * std::min(gap, 1.0);
      if (!(e <= comp_tol_)) return false;   // NaN fails
    }
    return true;
  }

  // The exact KKT point at the active set (x, y) identifies, if it passes the checks.
  bool polish(const Mat& H, const Vec& g, const Mat& C, const Vec& l, const Vec& u, const Vec& x, const Vec& y,
              Vec& xp) const {
    Vec v = C * x;
    std::vector<int> S;
    std::vector<char> up;
    for (Eigen::Index i = 0; i < y.size(); ++i) {
      const bool at_hi = y[i] > 0;
      const double dist = at_hi ? u[i] - v[i] : v[i] - l[i];
      if (std::abs(y[i]) > kYMin && dist <= kPolishRowTol * (1.0 + std::abs(v[i])))
        S.push_back(static_cast<int>(i)), up.push_back(at_hi);
    }
    return held_set_optimum(H, g, C, l, u, S, up, kkt_tol_, xp);
  }

  double damping_;
  bool skip_;
  double rank_tol_;
  bool guess_, warm_, polish_;
  double kkt_tol_, comp_tol_;
  int threads_, parallel_min_;   // T = min(threads_, B) from B >= parallel_min_ on, else 1
  Settings set_;
  int B_ = -1, P_ = -1, n_ = -1;
  std::vector<int> offs_;
  std::vector<Slot> slots_;   // (level, element) -> its state
  long solves_ = 0;
};

}  // namespace

PYBIND11_MODULE(_cascade, m) {
  m.doc() = "The eq. 5 cascade with ProxQP, element by element in C++, large batches over threads (see _cascade.cpp)";
  py::class_<stess::step::Plan>(m, "StepPlan")
      .def(py::init<const py::array&, const py::array&, const py::array&, const py::array&, const py::array&,
                    const py::array&, const py::array&, const py::array&, const py::array&, long long,
                    const py::array&, const py::list&, const py::dict&>(),
           py::arg("offsets"), py::arg("parents"), py::arg("kinds"), py::arg("joints"), py::arg("axes"),
           py::arg("dof_frame"), py::arg("dof_axis"), py::arg("revolute"), py::arg("ancestor"), py::arg("ee_frame"),
           py::arg("tcp"), py::arg("levels"), py::arg("policy"))
      .def_property_readonly("level_rows", &stess::step::Plan::level_rows);
  py::class_<Cascade>(m, "Cascade")
      .def(py::init<double, bool, double, bool, bool, bool, double, double, const py::dict&, int, int>(),
           py::arg("damping"), py::arg("skip_satisfied"), py::arg("rank_tol"), py::arg("guess_active_set"),
           py::arg("warm_start"), py::arg("polish"), py::arg("kkt_tol"), py::arg("complementarity_tol"),
           py::arg("settings"), py::arg("num_threads"), py::arg("parallel_min"))
      .def("step", &Cascade::step, py::arg("plan"), py::arg("q"), py::arg("theta"), py::arg("noise"))
      .def("solve", &Cascade::solve, py::arg("As"), py::arg("los"), py::arg("ups"), py::arg("record") = false)
      .def("reset", &Cascade::reset)
      .def_readonly("retries", &Cascade::retries)
      .def_readonly("polish_misses", &Cascade::polish_misses)
      .def_readonly("flagged", &Cascade::flagged_)
      .def_readonly("qp_solves", &Cascade::qp_solves)
      .def_readonly("guessed", &Cascade::guessed);
}
