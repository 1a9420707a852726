#include "lqtrack/hardware.hpp"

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
    default:
      return err.set(Status::kConfigRange, "plant.kind = %d, expected linear, hydraulic or arm",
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
  }
  io_.reset();
}

}  // namespace lqtrack
