// Task rows in C++ from a Kinematics' frames (F,B,4,4): SphereClearance's rows (tasks/clearance.py,
// `rows`) and a link-fixed point's or direction's world vector and Jacobian (torch_kinematics.py's
// position/point_jacobian/axis/axis_jacobian/ee_*, `point`). Used when Robot.use_kinematics(...,
// compiled_rows=True) and the frames are CPU float64 without a gradient to carry: Pinocchio's
// (a CompiledKinematics, kinematics_pinocchio.py) or pytorch-kinematics' (a Kinematics).
//
// The torch path costs ~50 small tensor ops a step (~250 us at B = 1, nearly all per-op
// overhead); here it is a few plain loops over the batch, the spheres and the obstacles.
// Each formula is the torch path's (geometry.py's signed distances and gradients with their
// tie rules, kinematics.py's sphere centres and Jacobian columns) written out per element, so
// the rows equal the torch rows to rounding (~1e-15), not bit for bit: sums are taken in
// another order. With n_closest the kept rows come sorted by e (ties: by row number), where
// torch.topk leaves them in no documented order. Both functions build their Jacobian columns
// with the same code (`Joints`). `near_pairs` picks the self-contact candidates SelfClearance.contacts
// recounts in torch.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include "_checked_array.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace py = pybind11;

namespace {

// Obstacle kinds and their parameter rows (kParams doubles each, the rest unused):
//   box:      centre (3), rotation box->world (3x3, row-major), half extents (3)
//   sphere:   centre (3), radius
//   plane:    unit normal (3), offset
//   cylinder: point (3), unit axis (3), radius
enum Kind : long long { kBox = 0, kSphere = 1, kPlane = 2, kCylinder = 3 };
constexpr py::ssize_t kParams = 15;

using stess::checked;

void index_range(const long long* idx, py::ssize_t count, py::ssize_t bound, const char* name, const char* what) {
  for (py::ssize_t i = 0; i < count; ++i)
    if (idx[i] < 0 || idx[i] >= bound)
      throw std::invalid_argument(std::string("argument '") + name + "': entry " + std::to_string(i) + " = " +
                                  std::to_string(idx[i]) + " is not a " + what + " in [0, " +
                                  std::to_string(bound) + ")");
}

inline double dot3(const double* a, const double* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

// The robot's joints as both functions take them: joint j acts in frame dof_frame[j] about (along) its
// local axis dof_axis[j], revolute or prismatic; ancestor[f, j] says whether joint j moves frame f.
struct Joints {
  const long long* frame;
  const double* axis;
  const bool* revolute;
  const bool* ancestor;
  py::ssize_t n;

  // Checked against F frames (the arguments' names are the Python ones).
  Joints(const py::array& dof_frame_a, const py::array& dof_axis_a, const py::array& revolute_a,
         const py::array& ancestor_a, py::ssize_t F) {
    std::vector<py::ssize_t> sd{-1};
    frame = checked<long long>(dof_frame_a, "dof_frame", 'i', sd, "(n,)");
    n = sd[0];
    std::vector<py::ssize_t> sa{n, 3}, sv{n}, sn{F, n};
    axis = checked<double>(dof_axis_a, "dof_axis", 'f', sa, "(n,3) like 'dof_frame'");
    revolute = checked<bool>(revolute_a, "revolute", 'b', sv, "(n,) like 'dof_frame'");
    ancestor = checked<bool>(ancestor_a, "ancestor", 'b', sn, "(F,n): F of 'frames', n of 'dof_frame'");
    index_range(frame, n, F, "dof_frame", "frame");
  }

  // World axes z (3n) and origins o (3n) of batch element b: z_j = R_j a_j, o_j = t_j.
  void world(const double* frames, py::ssize_t B, py::ssize_t b, double* z, double* o) const {
    for (py::ssize_t j = 0; j < n; ++j) {
      const double *T = frames + (frame[j] * B + b) * 16, *a = axis + 3 * j;
      for (int i = 0; i < 3; ++i) {
        z[3 * j + i] = dot3(T + 4 * i, a);
        o[3 * j + i] = T[4 * i + 3];
      }
    }
  }

  bool moves(py::ssize_t f, py::ssize_t j) const { return ancestor[f * n + j]; }

  // Column j (3) of the Jacobian of the homogeneous world vector (x, w) fixed in a frame that joint j
  // moves (`moves`; the column is 0 elsewhere): z_j x (x - w o_j) if revolute, w z_j if prismatic (a
  // point: w = 1, a direction: w = 0), kinematics.py's _jacobian_basis and _columns per element.
  void column(py::ssize_t j, const double* z, const double* o, const double* x, double w, double* col) const {
    const double* zj = z + 3 * j;
    if (revolute[j]) {
      const double* oj = o + 3 * j;
      double d[3] = {x[0] - w * oj[0], x[1] - w * oj[1], x[2] - w * oj[2]};
      col[0] = zj[1] * d[2] - zj[2] * d[1];
      col[1] = zj[2] * d[0] - zj[0] * d[2];
      col[2] = zj[0] * d[1] - zj[1] * d[0];
    } else {
      for (int i = 0; i < 3; ++i) col[i] = w * zj[i];
    }
  }
};

// Signed distance of x from obstacle (kind, p) and its unit gradient g, as geometry.py computes them.
double distance(long long kind, const double* p, const double* x, double* g) {
  switch (kind) {
    case kBox: {
      const double *c = p, *R = p + 3, *h = p + 12;
      double d[3] = {x[0] - c[0], x[1] - c[1], x[2] - c[2]};
      double out[3], sign[3], q[3];
      for (int i = 0; i < 3; ++i) {
        double local = d[0] * R[i] + d[1] * R[3 + i] + d[2] * R[6 + i];   // (x - c) @ R
        sign[i] = local >= 0 ? 1.0 : -1.0;                                 // where(local >= 0, 1, -1)
        q[i] = std::abs(local) - h[i];
        out[i] = std::max(q[i], 0.0) * sign[i];
      }
      double out_norm = std::sqrt(dot3(out, out));
      int face = 0;   // q.max(dim=-1): the first maximal axis
      for (int i = 1; i < 3; ++i)
        if (q[i] > q[face]) face = i;
      double gl[3] = {0.0, 0.0, 0.0};
      if (out_norm > 1e-12) {
        for (int i = 0; i < 3; ++i) gl[i] = out[i] / out_norm;
      } else {   // inside (or on the surface): the nearest face's normal
        gl[face] = sign[face];
      }
      for (int i = 0; i < 3; ++i) g[i] = dot3(gl, R + 3 * i);   // g_local @ R^T
      return out_norm + std::min(q[face], 0.0);
    }
    case kSphere: {
      double r[3] = {x[0] - p[0], x[1] - p[1], x[2] - p[2]};
      double n = std::sqrt(dot3(r, r));
      double s = std::max(n, 1e-12);   // clamp_min(1e-12): a centre on the obstacle's gets g = 0
      for (int i = 0; i < 3; ++i) g[i] = r[i] / s;
      return n - p[3];
    }
    case kPlane:
      for (int i = 0; i < 3; ++i) g[i] = p[i];
      return dot3(x, p) - p[3];
    default: {   // kCylinder (checked on entry)
      const double *c = p, *a = p + 3;
      double r[3] = {x[0] - c[0], x[1] - c[1], x[2] - c[2]};
      double t = dot3(r, a);
      for (int i = 0; i < 3; ++i) r[i] -= t * a[i];
      double n = std::sqrt(dot3(r, r));
      double s = std::max(n, 1e-12);
      for (int i = 0; i < 3; ++i) g[i] = r[i] / s;
      return n - p[6];
    }
  }
}

py::tuple rows(const py::array& frames_a, const py::array& sphere_frame_a, const py::array& sphere_local_a,
               const py::array& radii_a, const py::array& kinds_a, const py::array& params_a,
               std::optional<long long> n_closest, const py::array& dof_frame_a, const py::array& dof_axis_a,
               const py::array& revolute_a, const py::array& ancestor_a) {
  std::vector<py::ssize_t> sf{-1, -1, 4, 4}, ss{-1}, sl{-1, 3}, sr{-1}, sk{-1}, sp{-1, kParams};
  const double* frames = checked<double>(frames_a, "frames", 'f', sf, "(F,B,4,4)");
  const long long* sphere_frame = checked<long long>(sphere_frame_a, "sphere_frame", 'i', ss, "(S,)");
  const py::ssize_t F = sf[0], B = sf[1], S = ss[0];
  sl[0] = S;
  const double* sphere_local = checked<double>(sphere_local_a, "sphere_local", 'f', sl, "(S,3) like 'sphere_frame'");
  const double* radii = checked<double>(radii_a, "radii", 'f', sr, "(S,)");
  if (sr[0] != S)
    throw std::invalid_argument("argument 'radii': " + std::to_string(sr[0]) + " radii but the robot has " +
                                std::to_string(S) + " collision spheres ('sphere_frame')");
  const long long* kinds = checked<long long>(kinds_a, "kinds", 'i', sk, "(O,)");
  const py::ssize_t O = sk[0];
  sp[0] = O;
  const double* params = checked<double>(params_a, "params", 'f', sp, "(O,15) like 'kinds'");
  const Joints joints(dof_frame_a, dof_axis_a, revolute_a, ancestor_a, F);
  const py::ssize_t n = joints.n;
  if (S == 0) throw std::invalid_argument("argument 'sphere_frame': the robot has no collision spheres");
  if (O == 0) throw std::invalid_argument("argument 'kinds': no obstacles");
  index_range(sphere_frame, S, F, "sphere_frame", "frame");
  for (py::ssize_t o = 0; o < O; ++o) {
    if (kinds[o] < kBox || kinds[o] > kCylinder)
      throw std::invalid_argument("argument 'kinds': entry " + std::to_string(o) + " = " + std::to_string(kinds[o]) +
                                  " is not an obstacle kind (0 box, 1 sphere, 2 plane, 3 cylinder)");
    for (py::ssize_t i = 0; i < kParams; ++i)
      if (!std::isfinite(params[o * kParams + i]))
        throw std::invalid_argument("argument 'params': obstacle " + std::to_string(o) + " has a non-finite entry");
  }
  const py::ssize_t M = S * O;   // all rows, obstacle-major: row o*S + s
  if (n_closest && (*n_closest < 1 || *n_closest > M))
    throw std::invalid_argument("argument 'n_closest': must be in [1, " + std::to_string(M) + "], got " +
                                std::to_string(*n_closest));
  const py::ssize_t K = n_closest ? static_cast<py::ssize_t>(*n_closest) : M;

  py::array_t<double> e_out({B, K});
  py::array_t<double> J_out({B, K, n});
  double* e = e_out.mutable_data();
  double* J = J_out.mutable_data();
  {
    py::gil_scoped_release nogil;
    std::vector<double> c(3 * S), z(3 * n), org(3 * n), ev(M), g(3 * M);
    std::vector<py::ssize_t> order(M);
    for (py::ssize_t b = 0; b < B; ++b) {
      auto frame = [&](long long f) { return frames + (f * B + b) * 16; };   // (4,4) row-major
      for (py::ssize_t s = 0; s < S; ++s) {   // world centre: T @ [local; 1]
        const double *T = frame(sphere_frame[s]), *l = sphere_local + 3 * s;
        for (int i = 0; i < 3; ++i) c[3 * s + i] = dot3(T + 4 * i, l) + T[4 * i + 3];
      }
      joints.world(frames, B, b, z.data(), org.data());   // world joint axes z_j and origins o_j
      for (py::ssize_t o = 0; o < O; ++o)
        for (py::ssize_t s = 0; s < S; ++s) {
          py::ssize_t r = o * S + s;
          ev[r] = distance(kinds[o], params + o * kParams, &c[3 * s], &g[3 * r]) - radii[s];
        }
      std::iota(order.begin(), order.end(), py::ssize_t{0});
      if (n_closest) {   // the K smallest e ascending, ties by row; NaN last (as topk ranks it)
        std::partial_sort(order.begin(), order.begin() + K, order.end(), [&](py::ssize_t x, py::ssize_t y) {
          double u = ev[x], v = ev[y];
          if (std::isnan(u) != std::isnan(v)) return std::isnan(v);
          return u < v || (!(v < u) && x < y);   // NaN pairs: neither is less, so by row
        });
      }
      for (py::ssize_t k = 0; k < K; ++k) {   // J row = g^T J_s, J_s's columns the sphere centre's
        py::ssize_t r = order[k], s = r % S;
        const double *gr = &g[3 * r], *cs = &c[3 * s];
        double* Jr = J + (b * K + k) * n;
        e[b * K + k] = ev[r];
        for (py::ssize_t j = 0; j < n; ++j) {
          double col[3];
          if (!joints.moves(sphere_frame[s], j)) {
            Jr[j] = 0.0;
            continue;
          }
          joints.column(j, z.data(), org.data(), cs, 1.0, col);
          Jr[j] = dot3(gr, col);
        }
      }
    }
  }
  return py::make_tuple(e_out, J_out);
}

// The world vector x (B,3) of a point (w = 1) or direction (w = 0) fixed in frame `frame`, given there as
// `local` (P,3) with P = 1 (one for the whole batch) or B, and with `jacobian` its Jacobian (B,3,n).
py::tuple point(const py::array& frames_a, long long frame, const py::array& local_a, double w, bool jacobian,
                const py::array& dof_frame_a, const py::array& dof_axis_a, const py::array& revolute_a,
                const py::array& ancestor_a) {
  std::vector<py::ssize_t> sf{-1, -1, 4, 4}, sl{-1, 3};
  const double* frames = checked<double>(frames_a, "frames", 'f', sf, "(F,B,4,4)");
  const py::ssize_t F = sf[0], B = sf[1];
  const double* local = checked<double>(local_a, "local", 'f', sl, "(1,3) or (B,3)");
  const py::ssize_t P = sl[0];
  if (P != 1 && P != B)
    throw std::invalid_argument("argument 'local': expected (1, 3) or (" + std::to_string(B) + ", 3) for B = " +
                                std::to_string(B) + ", got (" + std::to_string(P) + ", 3)");
  if (frame < 0 || frame >= F)
    throw std::invalid_argument("argument 'frame': " + std::to_string(frame) + " is not a frame in [0, " +
                                std::to_string(F) + ")");
  if (w != 0.0 && w != 1.0)
    throw std::invalid_argument("argument 'w': 1 (a point) or 0 (a direction), got " + std::to_string(w));
  const Joints joints(dof_frame_a, dof_axis_a, revolute_a, ancestor_a, F);
  const py::ssize_t n = joints.n;

  py::array_t<double> x_out({B, py::ssize_t{3}});
  py::array_t<double> J_out(jacobian ? std::vector<py::ssize_t>{B, 3, n} : std::vector<py::ssize_t>{0});
  double* x = x_out.mutable_data();
  double* J = jacobian ? J_out.mutable_data() : nullptr;
  {
    py::gil_scoped_release nogil;
    std::vector<double> z(3 * n), org(3 * n);
    for (py::ssize_t b = 0; b < B; ++b) {
      const double *T = frames + (frame * B + b) * 16, *l = local + 3 * (P == 1 ? 0 : b);
      double* xb = x + 3 * b;
      for (int i = 0; i < 3; ++i) xb[i] = dot3(T + 4 * i, l) + (w == 1.0 ? T[4 * i + 3] : 0.0);   // T @ [l; w]
      if (!jacobian) continue;
      joints.world(frames, B, b, z.data(), org.data());
      double* Jb = J + b * 3 * n;   // (3,n) row-major
      for (py::ssize_t j = 0; j < n; ++j) {
        double col[3] = {0.0, 0.0, 0.0};
        if (joints.moves(frame, j)) joints.column(j, z.data(), org.data(), xb, w, col);
        for (int i = 0; i < 3; ++i) Jb[i * n + j] = col[i];
      }
    }
  }
  if (!jacobian) return py::make_tuple(x_out, py::none());
  return py::make_tuple(x_out, J_out);
}

// The (arm, row) pairs of SelfClearance's rows whose clearance |c[arm, a_r] - c[arm, b_r]| - rsum_r comes
// within `slack` of lim_r or below it: the only rows that can count as contacts. The caller recomputes
// those few with torch's own arithmetic, so the counts are torch's bit for bit; `slack` (>= 0) covers the
// rounding between the two (~1e-15 m here; squared, ~1e-17 against the ~2 rsum slack the slack adds).
py::array_t<long long> near_pairs(const py::array& centers_a, const py::array& a_a, const py::array& b_a,
                                  const py::array& rsum_a, const py::array& lim_a, double slack) {
  if (!(slack >= 0.0)) throw std::invalid_argument("argument 'slack': expected a number >= 0");
  std::vector<py::ssize_t> sc{-1, -1, 3}, sr{-1};
  const double* c = checked<double>(centers_a, "centers", 'f', sc, "(B,E,3)");
  const long long* a = checked<long long>(a_a, "a", 'i', sr, "(R,)");
  const py::ssize_t B = sc[0], E = sc[1], R = sr[0];
  std::vector<py::ssize_t> same{R};
  const long long* b = checked<long long>(b_a, "b", 'i', same, "(R,) like 'a'");
  const double* rsum = checked<double>(rsum_a, "rsum", 'f', same, "(R,) like 'a'");
  const double* lim = checked<double>(lim_a, "lim", 'f', same, "(R,) like 'a'");
  index_range(a, R, E, "a", "sphere of 'centers'");
  index_range(b, R, E, "b", "sphere of 'centers'");
  std::vector<long long> out;
  {
    py::gil_scoped_release release;
    // |d| - rsum < lim + slack as |d|^2 < (rsum + lim + slack)^2 (no row where that is <= 0): no sqrt
    std::vector<double> reach2(R);
    for (py::ssize_t r = 0; r < R; ++r) {
      const double reach = rsum[r] + lim[r] + slack;
      reach2[r] = reach > 0.0 ? reach * reach : -1.0;
    }
    for (py::ssize_t k = 0; k < B; ++k) {
      const double* ck = c + k * E * 3;
      for (py::ssize_t r = 0; r < R; ++r) {
        const double *x = ck + 3 * a[r], *y = ck + 3 * b[r];
        double d[3] = {x[0] - y[0], x[1] - y[1], x[2] - y[2]};
        if (dot3(d, d) < reach2[r]) {
          out.push_back(k);
          out.push_back(r);
        }
      }
    }
  }
  py::array_t<long long> result({static_cast<py::ssize_t>(out.size() / 2), static_cast<py::ssize_t>(2)});
  std::copy(out.begin(), out.end(), result.mutable_data());
  return result;
}

}  // namespace

PYBIND11_MODULE(_clearance, m) {
  m.doc() = "Task rows from a Kinematics' CPU float64 frames, in C++ (see _clearance.cpp): SphereClearance's "
            "rows and a link-fixed point's or direction's world vector and Jacobian";
  m.def("rows", &rows, py::arg("frames"), py::arg("sphere_frame"), py::arg("sphere_local"), py::arg("radii"),
        py::arg("kinds"), py::arg("params"), py::arg("n_closest"), py::arg("dof_frame"), py::arg("dof_axis"),
        py::arg("revolute"), py::arg("ancestor"),
        "(e (B,K), J (B,K,n)): e = sd_o(c_s) - r_s per (obstacle o, sphere s), row o*S + s, or with n_closest = k "
        "the k smallest per batch element in ascending order (ties by row), and J = grad sd_o(c_s)^T J_s");
  m.def("point", &point, py::arg("frames"), py::arg("frame"), py::arg("local"), py::arg("w"), py::arg("jacobian"),
        py::arg("dof_frame"), py::arg("dof_axis"), py::arg("revolute"), py::arg("ancestor"),
        "(x (B,3), J (B,3,n) or None): x = frames[frame] @ [local; w] for a point (w = 1) or direction (w = 0) "
        "given in that frame, local (1,3) or (B,3), and with jacobian=True dx/dq");
  m.def("near_pairs", &near_pairs, py::arg("centers"), py::arg("a"), py::arg("b"), py::arg("rsum"), py::arg("lim"),
        py::arg("slack"),
        "(K,2) int64 (arm, row): the rows r with |centers[arm, a[r]] - centers[arm, b[r]]| - rsum[r] < lim[r] + slack "
        "(SelfClearance.contacts' candidates, recomputed there in torch)");
}
