// Status codes of the runtime: every fallible call returns one, never throws.
// Each code has one fixed message (status_message); an Error adds the details
// (field, value found, value expected) formatted once, outside the control tick.
#pragma once

#include <cstdint>

namespace lqtrack {

enum class Status : std::uint16_t {
  kOk = 0,

  // Table file (docs/table-format.md), 100..199.
  kTableIo = 100,            // file cannot be opened or read
  kTableTooSmall,            // shorter than the fixed header
  kTableTooLarge,            // larger than the reader's size limit
  kTableBadMagic,
  kTableVersion,             // major version newer (or older) than this reader
  kTableIncompatibleFlags,   // an incompatible-feature bit this reader does not know
  kTableBadHeader,           // a header field out of its documented range
  kTableBadDtype,
  kTableBadLaw,
  kTableDimensions,          // dimensions out of range or inconsistent
  kTableZeroSamples,
  kTableSizeMismatch,        // the sections the header describes do not match the file size
  kTableTruncated,           // a section extends past the end of the file
  kTableMisaligned,          // a payload section not 64-byte aligned
  kTableBadProvenance,
  kTableCrc,                 // CRC-32 over header and payload does not match
  kTableNonFinite,           // NaN or Inf in the payload
  kTableExpectMismatch,      // dimensions do not match what the controller is configured for
  kTablePeriodMismatch,      // sample period does not match the controller rate
  kTableMissingSection,      // a section the configured controller needs is absent

  // Configuration (plant.toml, command line), 200..299.
  kConfigIo = 200,
  kConfigSyntax,
  kConfigUnknownKey,
  kConfigMissingKey,
  kConfigType,
  kConfigRange,
  kUsage,

  // Runtime faults, 300..399: the controller has gone to its safe state.
  kFaultSensor = 300,        // non-finite or out-of-range measurement
  kFaultDropout,             // stale or missing samples
  kFaultWatchdog,            // tracking error beyond the limit against the predicted trajectory
  kFaultSaturation,          // output saturated longer than the limit
  kFaultEndOfTable,          // end of the tables reached with at_end = "stop"
  kFaultOverrun,             // tick deadline missed in real-time mode
  kFaultNonFiniteOutput,     // the computed control is not finite (never committed)
  kNotLoaded,                // controller used before a table was loaded
  kFaultReferenceDry,        // preview: the streamed reference ran dry or broke (docs/faults.md)
};

// Fixed text for a code; never null.
const char* status_message(Status s);

// A status with a formatted detail line, e.g. "table.lqt: samples = 0, expected >= 1".
struct Error {
  Status status = Status::kOk;
  char message[320] = {0};

  bool ok() const { return status == Status::kOk; }
  // printf-style; truncates safely. Returns s so callers can `return err.set(...)`.
  Status set(Status s, const char* fmt, ...)
#if defined(__GNUC__)
      __attribute__((format(printf, 3, 4)))
#endif
      ;
};

// Shortest text that reads back as v ("0.3", "1e+300", "inf"), for messages that echo a number
// the user gave; buf needs 32 bytes. Returns buf.
char* format_shortest(char* buf, double v);

}  // namespace lqtrack
