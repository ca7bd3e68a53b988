// The chain of _chain.cpp (see its comment), shared with the one-call control step
// (hierarchy/backends/_cascade.cpp), which runs the same FK per batch element.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include "_checked_array.h"

#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>
#include <vector>

namespace stess::chain {

namespace py = pybind11;

inline std::string num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

[[noreturn]] inline void bad(const char* name, const std::string& what) {
  throw std::invalid_argument(std::string("argument '") + name + "': " + what);
}

enum Kind : long long { kFixed = 0, kRevolute = 1, kPrismatic = 2 };

// A rigid transform's rotation block: orthonormal to this (pytorch-kinematics keeps float32-rounded
// rotations for some formats, ~1e-7). It bounds every frame's rotation entries, so only the
// translations can overflow, and those are checked in frames().
constexpr double kOrthoTol = 1e-6;

class Chain {
 public:
  Chain(const py::array& offsets_a, const py::array& parents_a, const py::array& kinds_a, const py::array& joints_a,
        const py::array& axes_a) {
    std::vector<py::ssize_t> so{-1, 4, 4}, sp{-1}, sk{-1}, sj{-1}, sa{-1, 3};
    const double* offsets = checked<double>(offsets_a, "offsets", 'f', so, "(F,4,4)");
    F_ = so[0];
    sp[0] = sk[0] = sj[0] = F_;
    const long long* parents = checked<long long>(parents_a, "parents", 'i', sp, "(F,) like 'offsets'");
    const long long* kinds = checked<long long>(kinds_a, "kinds", 'i', sk, "(F,) like 'offsets'");
    const long long* joints = checked<long long>(joints_a, "joints", 'i', sj, "(F,) like 'offsets'");
    const double* axes = checked<double>(axes_a, "axes", 'f', sa, "(n,3)");
    n_ = sa[0];
    if (F_ == 0) bad("offsets", "the chain has no frames");
    for (py::ssize_t f = 0; f < F_; ++f) {
      const std::string at = "frame " + std::to_string(f);
      if (parents[f] < -1 || parents[f] >= f)
        bad("parents", at + " has parent " + std::to_string(parents[f]) +
                           ": a parent must be an earlier frame (or -1 for a root)");
      if (kinds[f] < kFixed || kinds[f] > kPrismatic)
        bad("kinds", at + " has joint type " + std::to_string(kinds[f]) + " (0 fixed, 1 revolute, 2 prismatic)");
      if (kinds[f] != kFixed && (joints[f] < 0 || joints[f] >= n_))
        bad("joints", at + " is driven by joint " + std::to_string(joints[f]) + ", not one in [0, " +
                          std::to_string(n_) + ") (the rows of 'axes')");
      const double* T = offsets + 16 * f;
      for (int i = 0; i < 16; ++i)
        if (!std::isfinite(T[i])) bad("offsets", at + " has a non-finite entry");
      if (T[12] != 0.0 || T[13] != 0.0 || T[14] != 0.0 || T[15] != 1.0)
        bad("offsets", at + ": the bottom row is not (0, 0, 0, 1)");
      for (int i = 0; i < 3; ++i)
        for (int k = 0; k < 3; ++k) {   // R R^T = I
          double d = T[4 * i] * T[4 * k] + T[4 * i + 1] * T[4 * k + 1] + T[4 * i + 2] * T[4 * k + 2];
          if (std::abs(d - (i == k ? 1.0 : 0.0)) > kOrthoTol)
            bad("offsets", at + ": the rotation block is not orthonormal (entry (" + std::to_string(i) + ", " +
                               std::to_string(k) + ") of R R^T is " + num(d) + ")");
        }
    }
    for (py::ssize_t j = 0; j < n_; ++j) {
      const double* a = axes + 3 * j;
      if (!std::isfinite(a[0]) || !std::isfinite(a[1]) || !std::isfinite(a[2]))
        bad("axes", "joint " + std::to_string(j) + " has a non-finite axis");
      double norm = std::sqrt(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
      if (std::abs(norm - 1.0) > kOrthoTol)
        bad("axes", "joint " + std::to_string(j) + " has an axis of norm " + num(norm) + ", not a unit vector");
    }
    offsets_.assign(offsets, offsets + 16 * F_);
    parents_.assign(parents, parents + F_);
    kinds_.assign(kinds, kinds + F_);
    joints_.assign(joints, joints + F_);
    axes_.assign(axes, axes + 3 * n_);
  }

  py::ssize_t num_frames() const { return F_; }
  py::ssize_t num_joints() const { return n_; }

  py::array_t<double> frames(const py::array& q_a) const {
    std::vector<py::ssize_t> sq{-1, n_};
    const std::string expected = "(B, " + std::to_string(n_) + "): B arms' joint values";
    const double* q = checked<double>(q_a, "q", 'f', sq, expected.c_str());
    const py::ssize_t B = sq[0];
    for (py::ssize_t i = 0; i < B * n_; ++i)
      if (!std::isfinite(q[i]))
        bad("q", "entry (" + std::to_string(i / n_) + ", " + std::to_string(i % n_) + ") is " + num(q[i]) +
                     ": joint values must be finite");
    py::array_t<double> out_a({F_, B, py::ssize_t{4}, py::ssize_t{4}});
    double* out = out_a.mutable_data();
    py::ssize_t overflow = -1;   // the first batch element whose frames did not come out finite
    {
      py::gil_scoped_release nogil;
      for (py::ssize_t b = 0; b < B && overflow < 0; ++b)
        if (!element(q + b * n_, out, B, b)) overflow = b;
    }
    if (overflow >= 0)
      bad("q", "the frames of batch element " + std::to_string(overflow) +
                   " overflow (a prismatic joint's value too large to place its links)");
    return out_a;
  }

  // The frames of batch element b (joint values qb, n of them) into out (F,B,4,4), the layout of
  // frames(); false where a translation did not come out finite. One element, no checks of qb.
  bool element(const double* qb, double* out, py::ssize_t B, py::ssize_t b) const {
    bool finite = true;
    for (py::ssize_t f = 0; f < F_; ++f) {
      const double* S = &offsets_[16 * f];   // row-major 4x4
      double L[12];                          // offset @ motion: its top three rows
      switch (kinds_[f]) {
        case kRevolute: {
          const double* k = &axes_[3 * joints_[f]];
          const double th = qb[joints_[f]];
          // axis_and_angle_to_matrix_33, term for term
          const double c = std::cos(th), s = std::sin(th), omc = 1 - c;
          const double kx = k[0], ky = k[1], kz = k[2];
          const double R[9] = {c + kx * kx * omc,      kx * ky * omc - kz * s, kx * kz * omc + ky * s,
                               ky * kx * omc + kz * s, c + ky * ky * omc,      ky * kz * omc - kx * s,
                               kz * kx * omc - ky * s, kz * ky * omc + kx * s, c + kz * kz * omc};
          for (int i = 0; i < 3; ++i) {
            const double* Si = S + 4 * i;
            for (int j = 0; j < 3; ++j) L[4 * i + j] = Si[0] * R[j] + Si[1] * R[3 + j] + Si[2] * R[6 + j];
            L[4 * i + 3] = Si[3];
          }
          break;
        }
        case kPrismatic: {
          const double* k = &axes_[3 * joints_[f]];
          const double d = qb[joints_[f]];
          const double p[3] = {k[0] * d, k[1] * d, k[2] * d};   // axis_and_d_to_pris_matrix
          for (int i = 0; i < 3; ++i) {
            const double* Si = S + 4 * i;
            for (int j = 0; j < 3; ++j) L[4 * i + j] = Si[j];
            L[4 * i + 3] = Si[0] * p[0] + Si[1] * p[1] + Si[2] * p[2] + Si[3];
          }
          break;
        }
        default:
          for (int i = 0; i < 12; ++i) L[i] = S[i];
      }
      double* W = out + (f * B + b) * 16;
      if (parents_[f] < 0) {
        for (int i = 0; i < 12; ++i) W[i] = L[i];
      } else {
        const double* P = out + (parents_[f] * B + b) * 16;
        for (int i = 0; i < 3; ++i) {
          const double* Pi = P + 4 * i;
          for (int j = 0; j < 3; ++j) W[4 * i + j] = Pi[0] * L[j] + Pi[1] * L[4 + j] + Pi[2] * L[8 + j];
          W[4 * i + 3] = Pi[0] * L[3] + Pi[1] * L[7] + Pi[2] * L[11] + Pi[3];
        }
      }
      W[12] = 0.0, W[13] = 0.0, W[14] = 0.0, W[15] = 1.0;
      // Rotations stay orthonormal (checked offsets and axes, a finite angle): only the translation can overflow.
      finite = finite && std::isfinite(W[3]) && std::isfinite(W[7]) && std::isfinite(W[11]);
    }
    return finite;
  }

 private:
  py::ssize_t F_ = 0, n_ = 0;
  std::vector<double> offsets_, axes_;
  std::vector<long long> parents_, kinds_, joints_;
};

}  // namespace stess::chain
