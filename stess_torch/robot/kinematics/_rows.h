// The row code of _clearance.cpp (see its comment), shared with the one-call control step
// (hierarchy/backends/_cascade.cpp), which computes the same rows per batch element.
#pragma once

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

namespace stess::rows {

namespace py = pybind11;


// Obstacle kinds and their parameter rows (kParams doubles each, the rest unused):
//   box:      centre (3), rotation box->world (3x3, row-major), half extents (3)
//   sphere:   centre (3), radius
//   plane:    unit normal (3), offset
//   cylinder: point (3), unit axis (3), radius
enum Kind : long long { kBox = 0, kSphere = 1, kPlane = 2, kCylinder = 3 };
constexpr py::ssize_t kParams = 15;


inline void index_range(const long long* idx, py::ssize_t count, py::ssize_t bound, const char* name, const char* what) {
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

  Joints(const long long* frame_, const double* axis_, const bool* revolute_, const bool* ancestor_, py::ssize_t n_)
      : frame(frame_), axis(axis_), revolute(revolute_), ancestor(ancestor_), n(n_) {}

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
inline double distance(long long kind, const double* p, const double* x, double* g) {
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

// The sphere-obstacle rows of rows() for one batch element: the robot's S spheres (frame, local centre,
// radius), O obstacles (kind, parameter row), all M = S*O rows or the K closest.
struct Spheres {
  const long long* sphere_frame;
  const double* sphere_local;
  const double* radii;
  py::ssize_t S;
  const long long* kinds;
  const double* params;
  py::ssize_t O;
  bool n_closest;   // keep the K smallest
  py::ssize_t K;
};

// Per-thread work space of clearance_element.
struct SphereScratch {
  std::vector<double> c, z, org, ev, g;
  std::vector<py::ssize_t> order;
  SphereScratch(py::ssize_t S, py::ssize_t n, py::ssize_t M) : c(3 * S), z(3 * n), org(3 * n), ev(M), g(3 * M), order(M) {}
};

// e (K) and J (K,n, row-major) of batch element b of frames (F,B,4,4).
inline void clearance_element(const Spheres& sp, const Joints& joints, const double* frames, py::ssize_t B,
                              py::ssize_t b, SphereScratch& w, double* e, double* J) {
  const long long* sphere_frame = sp.sphere_frame;
  const double *sphere_local = sp.sphere_local, *radii = sp.radii, *params = sp.params;
  const long long* kinds = sp.kinds;
  const py::ssize_t S = sp.S, O = sp.O, K = sp.K, n = joints.n;
  const bool n_closest = sp.n_closest;
  std::vector<double>&c = w.c, &z = w.z, &org = w.org, &ev = w.ev, &g = w.g;
  std::vector<py::ssize_t>& order = w.order;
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
      double* Jr = J + k * n;
      e[k] = ev[r];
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

// x (3) = frames[frame] @ [l; w] of batch element b, and with J (3,n row-major, or null) its Jacobian.
inline void point_element(const Joints& joints, const double* frames, py::ssize_t B, py::ssize_t b, long long frame,
                          const double* l, double w, double* z, double* org, double* xb, double* Jb) {
  const py::ssize_t n = joints.n;
  const double* T = frames + (frame * B + b) * 16;
  for (int i = 0; i < 3; ++i) xb[i] = dot3(T + 4 * i, l) + (w == 1.0 ? T[4 * i + 3] : 0.0);   // T @ [l; w]
  if (!Jb) return;
  joints.world(frames, B, b, z, org);
  for (py::ssize_t j = 0; j < n; ++j) {
    double col[3] = {0.0, 0.0, 0.0};
    if (joints.moves(frame, j)) joints.column(j, z, org, xb, w, col);
    for (int i = 0; i < 3; ++i) Jb[i * n + j] = col[i];
  }
}

}  // namespace stess::rows
