#include "lqtrack/urdf_table.hpp"

#include <cmath>

namespace lqtrack {

Status urdf_from_table(TableRow model, std::int64_t count, TableRow params, int param_count,
                       int axes, UrdfModel& arm, UrdfLaw& law, Error& err) {
  double values[urdf_model_values(kMaxUrdfJoints)];
  if (count < kUrdfHeaderValues || count > urdf_model_values(kMaxUrdfJoints)) {
    return err.set(Status::kTableDimensions, "section urdf_model has %lld values, expected %lld..%lld",
                   static_cast<long long>(count), static_cast<long long>(kUrdfHeaderValues),
                   static_cast<long long>(urdf_model_values(kMaxUrdfJoints)));
  }
  for (std::int64_t i = 0; i < count; ++i) values[i] = model[i];
  if (urdf_model_read(values, count, arm, err, "section urdf_model") != Status::kOk) {
    if (err.status == Status::kConfigRange) err.status = Status::kTableBadHeader;
    return err.status;
  }
  if (param_count != kUrdfLawParams + arm.nv) {
    return err.set(Status::kTableDimensions, "model_size = %d, law urdf_torque on %d joints expects %d",
                   param_count, arm.nv, kUrdfLawParams + arm.nv);
  }
  const double space = params[0];
  if (space != 0.0 && space != 1.0) {
    return err.set(Status::kTableBadHeader, "section model space = %.17g, expected 0 (joint) or 1 (task)",
                   space);
  }
  law = UrdfLaw();
  law.task = space == 1.0;
  law.axes = axes;
  for (int i = 0; i < 3; ++i) {
    const double r = params[1 + i];
    const bool used = law.task && i < axes;
    if (used ? !(r == 0.0 || r == 1.0 || r == 2.0) : r != -1.0) {
      return err.set(Status::kTableBadHeader, "section model rows[%d] = %.17g, expected %s", i, r,
                     used ? "0, 1 or 2 (x, y, z)" : "-1 (no task axis)");
    }
    law.rows[i] = used ? static_cast<int>(r) : 0;
  }
  law.null_kp = params[4];
  law.null_kd = params[5];
  law.coulomb_velocity = params[6];
  for (int i = 0; i < arm.nv; ++i) law.q_rest[i] = params[kUrdfLawParams + i];
  if (urdf_law_check(arm, law, err) != Status::kOk) {
    err.status = Status::kTableBadHeader;
    return err.status;
  }
  return Status::kOk;
}

}  // namespace lqtrack
