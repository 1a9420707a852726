// A kUrdfTorque table's arm and law (docs/table-format.md, sections urdf_model and model):
// read and checked by the table reader at load time and again by the controller at configure,
// never in the tick.
#pragma once

#include <cstdint>

#include "lqtrack/status.hpp"
#include "lqtrack/table.hpp"
#include "lqtrack/urdf_law.hpp"
#include "lqtrack/urdf_model.hpp"

namespace lqtrack {

// model: the urdf_model section (float64, count values); params: the model section
// (kUrdfLawParams + nv values); axes: the table's J. Refusals name the section and the field.
Status urdf_from_table(TableRow model, std::int64_t count, TableRow params, int param_count,
                       int axes, UrdfModel& arm, UrdfLaw& law, Error& err);

}  // namespace lqtrack
