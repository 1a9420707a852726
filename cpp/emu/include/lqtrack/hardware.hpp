// The whole emulated machine a HIL run drives: one plant (linear, hydraulic or arm) behind one
// emulated I/O card, configured from plain parameter structs (filled by the PLANT.toml parser or
// the bindings). The controller only ever gets io(); plant() is for logging the true outputs.
#pragma once

#include <cstdint>

#include "lqtrack/arm_plant.hpp"
#include "lqtrack/emulated_io.hpp"
#include "lqtrack/hydraulic_plant.hpp"
#include "lqtrack/linear_plant.hpp"
#include "lqtrack/urdf_plant.hpp"

namespace lqtrack {

enum class PlantKind : std::uint8_t { kLinear = 0, kHydraulic = 1, kArm = 2, kUrdf = 3 };

struct HardwareParams {
  PlantKind kind = PlantKind::kHydraulic;
  LinearPlantParams linear;       // used when kind == kLinear
  HydraulicParams hydraulic;      // used when kind == kHydraulic
  ArmPlantParams arm;             // used when kind == kArm
  UrdfPlantParams urdf;           // used when kind == kUrdf
  IoParams io;
};

class EmulatedHardware {
 public:
  EmulatedHardware() = default;
  EmulatedHardware(const EmulatedHardware&) = delete;  // the card points into this object
  EmulatedHardware& operator=(const EmulatedHardware&) = delete;

  // Configures the selected plant (keys "plant.<kind>.*") and the card ("card.*").
  Status configure(const HardwareParams& p, Error& err);
  bool configured() const { return plant_ != nullptr; }
  // Plant back to its initial state and step 0, card back to its just-configured state (noise
  // reseeded, D/A at 0): the next run repeats the last one bit for bit.
  void reset();
  PlantKind kind() const { return kind_; }
  EmulatedIo& io() { return io_; }
  Plant& plant() { return *plant_; }
  const LinearPlant& linear() const { return linear_; }
  const HydraulicPlant& hydraulic() const { return hydraulic_; }
  const ArmPlant& arm() const { return arm_; }
  // The true state per axis of a linear or hydraulic plant (none for the arm): what a log
  // with an estimate shows beside the estimate.
  int true_states() const;
  const double* true_state(int axis) const;
  // The truth an emulator reports (the I/O link's truth values): the true outputs, then each
  // axis's true state where all fit in kMaxChannels. Returns the count.
  int truth_count() const;
  int truth(double* v) const;

 private:
  PlantKind kind_ = PlantKind::kHydraulic;
  LinearPlant linear_;
  HydraulicPlant hydraulic_;
  ArmPlant arm_;
  UrdfPlant urdf_;
  EmulatedIo io_;
  Plant* plant_ = nullptr;
};

}  // namespace lqtrack
