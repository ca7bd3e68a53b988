// Forward kinematics of a pytorch-kinematics chain in C++ (compiled_chain.py's CompiledChain, used by
// Robot.use_kinematics("compiled")): the (F,B,4,4) world frames of every chain frame for B arms in one call.
//
// PinocchioChain reads its frames out of Pinocchio one SE3 at a time, a Python call each (~0.8 us a
// frame); here the whole batch is one call. The chain comes as pytorch-kinematics lays it out
// (chain.py's _fk_impl): frame f has a parent frame (-1: a root, else an earlier frame), a fixed
// offset (F,4,4) and a joint type (0 fixed, 1 revolute, 2 prismatic) driven by joint q[:, joint[f]]
// about or along axes[joint[f]], and
//     T[f] = T[parent[f]] @ (offset[f] @ motion_f(q)),
// motion a rotation by pytorch-kinematics' axis-angle formula (axis_and_angle_to_matrix_33, written
// out below in its own operation order) or a translation by axis * q. The products are its 4x4
// ones with the terms it multiplies by the zero and one of the bottom row left out (adding an exact
// zero, or multiplying by one, changes nothing but the sign of a zero), so the frames agree with it
// to rounding (~1e-16; cos and sin are glibc's here, not ATen's), not bit for bit.
//
// The chain is checked once, when a Chain is built; frames() checks q (shape, dtype, finite) and
// that the frames came out finite (a prismatic joint's q can be finite and still overflow them).
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>

#include "_chain.h"

namespace py = pybind11;
using stess::chain::Chain;

PYBIND11_MODULE(_chain, m) {
  m.doc() = "Forward kinematics of a pytorch-kinematics chain, a batch of arms per call, in C++ (see _chain.cpp)";
  py::class_<Chain>(m, "Chain")
      .def(py::init<const py::array&, const py::array&, const py::array&, const py::array&, const py::array&>(),
           py::arg("offsets"), py::arg("parents"), py::arg("kinds"), py::arg("joints"), py::arg("axes"),
           "A chain of F frames and n joints, checked and copied: offsets (F,4,4) float64 rigid transforms, "
           "parents (F,) int64 (-1 or an earlier frame), kinds (F,) int64 (0 fixed, 1 revolute, 2 prismatic), "
           "joints (F,) int64 (the joint driving each moving frame, in [0, n); ignored for fixed ones), "
           "axes (n,3) float64 unit vectors")
      .def_property_readonly("num_frames", &Chain::num_frames)
      .def_property_readonly("num_joints", &Chain::num_joints)
      .def("frames", &Chain::frames, py::arg("q"),
           "(F,B,4,4) world frames T[f] = T[parent] @ offset[f] @ motion_f(q) at q (B,n) float64, C-contiguous");
}
