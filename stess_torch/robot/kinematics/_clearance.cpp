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

#include "_rows.h"

#include <optional>
#include <string>
#include <vector>

namespace py = pybind11;

namespace {

using namespace stess::rows;
using stess::checked;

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
  const Spheres spheres{sphere_frame, sphere_local, radii, S, kinds, params, O, bool(n_closest), K};
  {
    py::gil_scoped_release nogil;
    SphereScratch w(S, n, M);
    for (py::ssize_t b = 0; b < B; ++b) clearance_element(spheres, joints, frames, B, b, w, e + b * K, J + b * K * n);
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
    for (py::ssize_t b = 0; b < B; ++b)
      point_element(joints, frames, B, b, frame, local + 3 * (P == 1 ? 0 : b), w, z.data(), org.data(), x + 3 * b,
                    jacobian ? J + b * 3 * n : nullptr);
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
