// SphereClearance's rows (tasks/definitions.py) in C++, from the frames of a CompiledKinematics
// (Pinocchio's FK, kinematics_pinocchio.py); used when Robot.use_kinematics(..., compiled_rows=True).
//
// The torch path costs ~50 small tensor ops a step (~250 us at B = 1, nearly all per-op
// overhead); here it is a few plain loops over the batch, the spheres and the obstacles.
// Each formula is the torch path's (geometry.py's signed distances and gradients with their
// tie rules, kinematics.py's sphere centres and Jacobian columns) written out per element, so
// the rows equal the torch rows to rounding (~1e-15), not bit for bit: sums are taken in
// another order. With n_closest the kept rows come sorted by e (ties: by row number), where
// torch.topk leaves them in no documented order.
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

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

std::string shape_of(const py::array& a) {
  std::string s = "(";
  for (py::ssize_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

// The data of argument `name` after checking its dtype (kind 'f', 'i' or 'b' and item size),
// C order and shape (-1: any size; the sizes found are written back).
template <class T>
const T* checked(const py::array& a, const char* name, char kind, std::vector<py::ssize_t>& shape,
                 const char* expected) {
  bool ok = a.dtype().kind() == kind && a.itemsize() == static_cast<py::ssize_t>(sizeof(T)) &&
            (a.flags() & py::array::c_style) && a.ndim() == static_cast<py::ssize_t>(shape.size());
  for (size_t i = 0; ok && i < shape.size(); ++i) ok = shape[i] < 0 || shape[i] == a.shape(i);
  if (!ok) {
    const char* type = kind == 'f' ? "float64" : kind == 'i' ? "int64" : "bool";
    throw std::invalid_argument(std::string("argument '") + name + "': expected a C-contiguous " + type + " array " +
                                expected + ", got " + std::string(py::str(a.dtype())) + " of shape " + shape_of(a));
  }
  for (size_t i = 0; i < shape.size(); ++i) shape[i] = a.shape(i);
  return static_cast<const T*>(a.data());
}

void index_range(const long long* idx, py::ssize_t count, py::ssize_t bound, const char* name, const char* what) {
  for (py::ssize_t i = 0; i < count; ++i)
    if (idx[i] < 0 || idx[i] >= bound)
      throw std::invalid_argument(std::string("argument '") + name + "': entry " + std::to_string(i) + " = " +
                                  std::to_string(idx[i]) + " is not a " + what + " in [0, " +
                                  std::to_string(bound) + ")");
}

inline double dot3(const double* a, const double* b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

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
  std::vector<py::ssize_t> sf{-1, -1, 4, 4}, ss{-1}, sl{-1, 3}, sr{-1}, sk{-1}, sp{-1, kParams}, sd{-1}, sa{-1, 3},
      sv{-1}, sn{-1, -1};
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
  const long long* dof_frame = checked<long long>(dof_frame_a, "dof_frame", 'i', sd, "(n,)");
  const py::ssize_t n = sd[0];
  sa[0] = n;
  sv[0] = n;
  sn[0] = F;
  sn[1] = n;
  const double* dof_axis = checked<double>(dof_axis_a, "dof_axis", 'f', sa, "(n,3) like 'dof_frame'");
  const bool* revolute = checked<bool>(revolute_a, "revolute", 'b', sv, "(n,) like 'dof_frame'");
  const bool* ancestor = checked<bool>(ancestor_a, "ancestor", 'b', sn, "(F,n): F of 'frames', n of 'dof_frame'");
  if (S == 0) throw std::invalid_argument("argument 'sphere_frame': the robot has no collision spheres");
  if (O == 0) throw std::invalid_argument("argument 'kinds': no obstacles");
  index_range(sphere_frame, S, F, "sphere_frame", "frame");
  index_range(dof_frame, n, F, "dof_frame", "frame");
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
      for (py::ssize_t j = 0; j < n; ++j) {   // world joint axis z_j = R a_j and origin o_j
        const double *T = frame(dof_frame[j]), *a = dof_axis + 3 * j;
        for (int i = 0; i < 3; ++i) {
          z[3 * j + i] = dot3(T + 4 * i, a);
          org[3 * j + i] = T[4 * i + 3];
        }
      }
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
      for (py::ssize_t k = 0; k < K; ++k) {   // J row = g^T J_s, column j: g.(z_j x (c_s - o_j)), g.z_j or 0
        py::ssize_t r = order[k], s = r % S;
        const double *gr = &g[3 * r], *cs = &c[3 * s];
        const bool* anc = ancestor + sphere_frame[s] * n;
        double* Jr = J + (b * K + k) * n;
        e[b * K + k] = ev[r];
        for (py::ssize_t j = 0; j < n; ++j) {
          const double* zj = &z[3 * j];
          if (!anc[j]) {
            Jr[j] = 0.0;
          } else if (revolute[j]) {
            double d[3] = {cs[0] - org[3 * j], cs[1] - org[3 * j + 1], cs[2] - org[3 * j + 2]};
            double zxd[3] = {zj[1] * d[2] - zj[2] * d[1], zj[2] * d[0] - zj[0] * d[2], zj[0] * d[1] - zj[1] * d[0]};
            Jr[j] = dot3(gr, zxd);
          } else {
            Jr[j] = dot3(gr, zj);
          }
        }
      }
    }
  }
  return py::make_tuple(e_out, J_out);
}

}  // namespace

PYBIND11_MODULE(_clearance, m) {
  m.doc() = "SphereClearance's rows from a CompiledKinematics' frames, in C++ (see _clearance.cpp)";
  m.def("rows", &rows, py::arg("frames"), py::arg("sphere_frame"), py::arg("sphere_local"), py::arg("radii"),
        py::arg("kinds"), py::arg("params"), py::arg("n_closest"), py::arg("dof_frame"), py::arg("dof_axis"),
        py::arg("revolute"), py::arg("ancestor"),
        "(e (B,K), J (B,K,n)): e = sd_o(c_s) - r_s per (obstacle o, sphere s), row o*S + s, or with n_closest = k "
        "the k smallest per batch element in ascending order (ties by row), and J = grad sd_o(c_s)^T J_s");
}
