// The runtime's URDF arm model (cpp/core urdf_model.hpp) for Python: built from the values of a
// exported values (docs/arms.md), evaluated by the compiled code, so tests compare what the
// controller computes with pinocchio and MuJoCo.
#include <pybind11/eigen.h>
#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <stdexcept>
#include <string>
#include <vector>

#include "lqtrack/urdf_law.hpp"
#include "lqtrack/urdf_model.hpp"
#include "lqtrack/urdf_plant.hpp"

namespace py = pybind11;

namespace lqtrack::bindings {

namespace {

using Array = py::array_t<double, py::array::c_style | py::array::forcecast>;

class PyUrdfModel {
 public:
  explicit PyUrdfModel(const Array& values) {
    if (values.ndim() != 1) throw std::invalid_argument("urdf_model: expected a 1-D array of values");
    Error err;
    if (urdf_model_read(values.data(), values.shape(0), model_, err) != Status::kOk) {
      throw std::invalid_argument(err.message);
    }
  }

  int nv() const { return model_.nv; }

  Eigen::MatrixXd inertia(const Array& q) const {
    UrdfPose s;
    urdf_pose(model_, vec(q, "q"), s);
    UrdfMat M;
    urdf_inertia(model_, s, M);
    return M;
  }

  Eigen::VectorXd bias(const Array& q, const Array& qd) const {
    UrdfPose s;
    urdf_pose(model_, vec(q, "q"), s);
    UrdfVec b;
    urdf_bias(model_, s, vec(qd, "qd"), b);
    return b;
  }

  Eigen::VectorXd rnea(const Array& q, const Array& qd, const Array& qdd) const {
    UrdfPose s;
    urdf_pose(model_, vec(q, "q"), s);
    UrdfVec tau;
    urdf_rnea(model_, s, vec(qd, "qd"), vec(qdd, "qdd"), true, tau);
    return tau;
  }

  Eigen::MatrixXd jacobian(const Array& q) const {
    UrdfPose s;
    urdf_pose(model_, vec(q, "q"), s);
    UrdfJac J;
    urdf_jacobian(model_, s, J);
    return J;
  }

  py::tuple frame(const Array& q) const {
    UrdfPose s;
    urdf_pose(model_, vec(q, "q"), s);
    return py::make_tuple(Eigen::Vector3d(s.frame_p), Eigen::Matrix3d(s.frame_R));
  }

  Eigen::Vector3d jdot_qdot(const Array& q, const Array& qd) const {
    UrdfPose s;
    urdf_pose(model_, vec(q, "q"), s);
    return urdf_jdot_qdot(model_, s, vec(qd, "qd"));
  }

  // The computed-torque law (urdf_law.hpp): rows empty for joint space.
  Eigen::VectorXd law_torque(const Array& q, const Array& qd, const Array& u, const std::vector<int>& rows,
                             double null_kp, double null_kd, const Array& q_rest,
                             double coulomb_velocity) const {
    UrdfLaw law;
    law.task = !rows.empty();
    law.axes = law.task ? static_cast<int>(rows.size()) : model_.nv;
    if (rows.size() > 3) throw std::invalid_argument("urdf law: at most 3 task rows");
    for (std::size_t i = 0; i < rows.size(); ++i) law.rows[i] = rows[i];
    law.null_kp = null_kp;
    law.null_kd = null_kd;
    law.coulomb_velocity = coulomb_velocity;
    const double* qr = vec(q_rest, "q_rest");
    for (int i = 0; i < model_.nv; ++i) law.q_rest[i] = qr[i];
    Error err;
    if (urdf_law_check(model_, law, err) != Status::kOk) throw std::invalid_argument(err.message);
    if (u.ndim() != 1 || u.shape(0) != law.axes) {
      throw std::invalid_argument("urdf law: u must have " + std::to_string(law.axes) + " values");
    }
    UrdfPose s;
    urdf_pose(model_, vec(q, "q"), s);
    Eigen::VectorXd tau(model_.nv);
    urdf_law_torque(model_, law, s, vec(q, "q"), vec(qd, "qd"), u.data(), tau.data());
    return tau;
  }

  const UrdfModel& model() const { return model_; }

  Array values() const {
    Array out(urdf_model_values(model_.nv));
    urdf_model_write(model_, out.mutable_data());
    return out;
  }

 private:
  const double* vec(const Array& a, const char* name) const {
    if (a.ndim() != 1 || a.shape(0) != model_.nv) {
      throw std::invalid_argument(std::string("urdf_model: ") + name + " must have " +
                                  std::to_string(model_.nv) + " values");
    }
    return a.data();
  }

  UrdfModel model_;
};

class PyUrdfPlant {
 public:
  PyUrdfPlant(const PyUrdfModel& model, const Array& tau_max, double coulomb_velocity, double T,
              double sub_rate, const Array& q0, const Array& qd0) {
    UrdfPlantParams p;
    p.model = model.model();
    const int nv = p.model.nv;
    auto fill = [nv](const Array& a, const char* name, double* out) {
      if (a.ndim() != 1 || a.shape(0) != nv) {
        throw std::invalid_argument(std::string("UrdfPlant: ") + name + " must have " + std::to_string(nv) +
                                    " values");
      }
      for (int i = 0; i < nv; ++i) out[i] = a.data()[i];
    };
    fill(tau_max, "tau_max", p.tau_max);
    fill(q0, "q0", p.q0);
    fill(qd0, "qd0", p.qd0);
    p.coulomb_velocity = coulomb_velocity;
    p.T = T;
    p.sub_rate = sub_rate;
    Error err;
    if (plant_.configure(p, err) != Status::kOk) throw std::invalid_argument(err.message);
  }

  void step(const Array& tau) {
    if (tau.ndim() != 1 || tau.shape(0) != plant_.inputs()) {
      throw std::invalid_argument("UrdfPlant.step: tau must have " + std::to_string(plant_.inputs()) + " values");
    }
    plant_.step(tau.data());
  }
  Eigen::VectorXd q() const { return plant_.q(); }
  Eigen::VectorXd qd() const { return plant_.qd(); }
  Eigen::Vector3d frame_position() const {
    double y[3 + kMaxUrdfJoints];
    plant_.true_outputs(y);
    return Eigen::Vector3d(y[0], y[1], y[2]);
  }
  double energy() const { return plant_.energy(); }
  double time() const { return plant_.time(); }

 private:
  UrdfPlant plant_;
};

}  // namespace

void bind_urdf(py::module_& m) {
  py::class_<PyUrdfModel>(m, "UrdfModel",
                          "The runtime's URDF arm model from its exported values "
                          "(docs/arms.md); tau = M(q) q'' + b(q, q').")
      .def(py::init<const Array&>(), py::arg("values"))
      .def_property_readonly("nv", &PyUrdfModel::nv)
      .def("inertia", &PyUrdfModel::inertia, py::arg("q"), "M(q), composite rigid bodies")
      .def("bias", &PyUrdfModel::bias, py::arg("q"), py::arg("qd"), "b(q, q') = C q' + g")
      .def("rnea", &PyUrdfModel::rnea, py::arg("q"), py::arg("qd"), py::arg("qdd"),
           "M q'' + b, Newton-Euler")
      .def("jacobian", &PyUrdfModel::jacobian, py::arg("q"),
           "the frame's 6 x nv Jacobian: origin velocity, then angular velocity, base axes")
      .def("frame", &PyUrdfModel::frame, py::arg("q"), "(position, rotation) of the frame")
      .def("jdot_qdot", &PyUrdfModel::jdot_qdot, py::arg("q"), py::arg("qd"),
           "J'q': the frame origin's acceleration at q'' = 0, no gravity")
      .def("law_torque", &PyUrdfModel::law_torque, py::arg("q"), py::arg("qd"), py::arg("u"),
           py::arg("rows"), py::arg("null_kp"), py::arg("null_kd"), py::arg("q_rest"),
           py::arg("coulomb_velocity") = 0.01,
           "computed torque: joint space (rows = []) a = u; task space a = J+(u - J'q') + N z")
      .def("values", &PyUrdfModel::values, "the exported values, as read");
  py::class_<PyUrdfPlant>(m, "UrdfPlant",
                          "The emulated URDF arm (cpp/emu urdf_plant.hpp): RK4 at the sub-rate, torques "
                          "clamped (tau_max 0: the URDF effort).")
      .def(py::init<const PyUrdfModel&, const Array&, double, double, double, const Array&, const Array&>(),
           py::arg("model"), py::arg("tau_max"), py::arg("coulomb_velocity") = 0.01, py::arg("T") = 0.01,
           py::arg("sub_rate") = 1000.0, py::arg("q0"), py::arg("qd0"))
      .def("step", &PyUrdfPlant::step, py::arg("tau"), "advance one period T, tau held")
      .def_property_readonly("q", &PyUrdfPlant::q)
      .def_property_readonly("qd", &PyUrdfPlant::qd)
      .def_property_readonly("frame_position", &PyUrdfPlant::frame_position)
      .def_property_readonly("energy", &PyUrdfPlant::energy)
      .def_property_readonly("time", &PyUrdfPlant::time);
}

}  // namespace lqtrack::bindings
