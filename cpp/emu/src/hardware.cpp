#include "lqtrack/hardware.hpp"

#include <cstring>

namespace lqtrack {

Status EmulatedHardware::configure(const HardwareParams& p, Error& err) {
  plant_ = nullptr;
  Plant* plant = nullptr;
  switch (p.kind) {
    case PlantKind::kLinear:
      if (linear_.configure(p.linear, err, "plant.linear") != Status::kOk) return err.status;
      plant = &linear_;
      break;
    case PlantKind::kHydraulic:
      if (hydraulic_.configure(p.hydraulic, err, "plant.hydraulic") != Status::kOk) return err.status;
      plant = &hydraulic_;
      break;
    case PlantKind::kArm:
      if (arm_.configure(p.arm, err, "plant.arm") != Status::kOk) return err.status;
      plant = &arm_;
      break;
    case PlantKind::kUrdf:
      if (urdf_.configure(p.urdf, err, "plant") != Status::kOk) return err.status;
      plant = &urdf_;
      break;
    default:
      return err.set(Status::kConfigRange, "plant.kind = %d, expected linear, hydraulic, arm or urdf",
                     static_cast<int>(p.kind));
  }
  if (io_.configure(*plant, p.io, err, "card") != Status::kOk) return err.status;
  kind_ = p.kind;
  plant_ = plant;
  return Status::kOk;
}

void EmulatedHardware::reset() {
  switch (kind_) {
    case PlantKind::kLinear: linear_.reset(); break;
    case PlantKind::kHydraulic: hydraulic_.reset(); break;
    case PlantKind::kArm: arm_.reset(); break;
    case PlantKind::kUrdf: urdf_.reset(); break;
  }
  io_.reset();
}

int EmulatedHardware::true_states() const {
  if (kind_ == PlantKind::kArm || kind_ == PlantKind::kUrdf) return 0;
  return (kind_ == PlantKind::kHydraulic ? hydraulic_.linear() : linear_).states();
}

const double* EmulatedHardware::true_state(int axis) const {
  return (kind_ == PlantKind::kHydraulic ? hydraulic_.linear() : linear_).state(axis);
}

int EmulatedHardware::truth_count() const {
  const int nout = plant_->outputs();
  const int axes = kind_ == PlantKind::kArm || kind_ == PlantKind::kUrdf ? 0 : (kind_ == PlantKind::kHydraulic ? hydraulic_.linear() : linear_).axes();
  const int all = nout + axes * true_states();
  return all <= kMaxChannels ? all : nout;
}

int EmulatedHardware::truth(double* v) const {
  plant_->true_outputs(v);
  const int nout = plant_->outputs(), n = truth_count(), ns = true_states();
  for (int j = 0; nout + j * ns < n; ++j) {
    std::memcpy(v + nout + j * ns, true_state(j), sizeof(double) * static_cast<std::size_t>(ns));
  }
  return n;
}

}  // namespace lqtrack
