// The one declarative table of PLANT.toml keys: name, type, range, default, unit and doc of each.
// The reader (config.cpp) takes its key lists, ranges and defaults from it; the bindings expose
// it as _runtime.plant_schema() (the job's [hardware] mapping and the key tables of
// docs/runtime-config.md are made from that).
#pragma once

#include <cstddef>
#include <cstdint>

namespace lqtrack {

// The plant kinds of PLANT.toml's plant.kind, in the schema's order.
enum class PlantModel : std::uint8_t {
  kHydraulic = 0,
  kSingleIntegrator = 1,
  kDoubleIntegrator = 2,
  kLti = 3,
  kTwoLinkArm = 4,
  kUrdf = 5,  // a serial arm from its URDF, as the exported model of docs/arms.md
};
constexpr int kPlantModels = 6;
const char* plant_model_name(PlantModel m);  // "hydraulic", ..., "two_link_arm"

enum class KeyType : std::uint8_t { kString, kInteger, kNumber, kBoolean, kMatrix, kTables };

// How many values a key takes.
enum class KeyShape : std::uint8_t {
  kOne,        // one value
  kPerAxis,    // one value for every axis, or an array of `axes`
  kPerInput,   // one value for every input channel, or one per channel
  kPerOutput,  // ... output channel
  kPerJoint,   // the arm's joints (two_link_arm: 2, urdf: nv): one value or one per joint
  kPair,       // exactly an array of 2
  kState,      // x0: n numbers (every axis) or `axes` arrays of n
  kMatrix,     // an array of arrays
  kEvents,     // [[section.key]] tables
  kJoints,     // an array of one value per joint (two_link_arm: 2, urdf: nv)
  kValues,     // an array of numbers whose length the key's doc gives
};

struct SchemaKey {
  const char* section;  // "plant", "card", "card.fault", "card.stall", "controller", "faults"
  const char* name;
  const char* kinds;    // plant kinds it belongs to, space separated; "" for every kind
  KeyType type;
  KeyShape shape;
  double lo, hi;        // number and integer range
  bool lo_open, hi_open;
  bool allow_inf;       // -inf / inf accepted (limits)
  bool required;
  double default_value;      // NaN when the key has no numeric default
  const char* default_text;  // the default as the docs show it
  const char* choices;       // kString: the accepted values, space separated
  const char* expected;      // what a message says was expected
  const char* unit;
  const char* doc;
};

// Every row, in the order of docs/runtime-config.md.
const SchemaKey* plant_schema(std::size_t& count);
// The row of section.name, or nullptr.
const SchemaKey* schema_key(const char* section, const char* name);
// Whether row `k` belongs to plant kind `m` (rows of other sections belong to every kind).
bool schema_key_for(const SchemaKey& k, PlantModel m);
// Whether x is in the row's range (NaN never; +-inf only with allow_inf).
bool schema_in_range(const SchemaKey& k, double x);

}  // namespace lqtrack
