#include "lqtrack/status.hpp"

#include <charconv>
#include <cstdarg>
#include <cstdio>

namespace lqtrack {

const char* status_message(Status s) {
  switch (s) {
    case Status::kOk: return "ok";
    case Status::kTableIo: return "table file cannot be read";
    case Status::kTableTooSmall: return "table file shorter than its header";
    case Status::kTableTooLarge: return "table file larger than the reader accepts";
    case Status::kTableBadMagic: return "not an lqtrack table file (bad magic)";
    case Status::kTableVersion: return "table format version not supported by this reader";
    case Status::kTableIncompatibleFlags: return "table uses a feature this reader does not know";
    case Status::kTableBadHeader: return "table header field out of range";
    case Status::kTableBadDtype: return "table element type not supported";
    case Status::kTableBadLaw: return "table control law not known";
    case Status::kTableDimensions: return "table dimensions out of range";
    case Status::kTableZeroSamples: return "table has no samples";
    case Status::kTableSizeMismatch: return "table size does not match its header";
    case Status::kTableTruncated: return "table file truncated";
    case Status::kTableMisaligned: return "table payload section not 64-byte aligned";
    case Status::kTableBadProvenance: return "table provenance record malformed";
    case Status::kTableCrc: return "table checksum (CRC-32) mismatch";
    case Status::kTableNonFinite: return "table holds a non-finite value";
    case Status::kTableExpectMismatch: return "table dimensions do not match the controller";
    case Status::kTablePeriodMismatch: return "table sample period does not match the controller rate";
    case Status::kTableMissingSection: return "table lacks a section the controller needs";
    case Status::kConfigIo: return "configuration file cannot be read";
    case Status::kConfigSyntax: return "configuration syntax error";
    case Status::kConfigUnknownKey: return "unknown configuration key";
    case Status::kConfigMissingKey: return "missing configuration key";
    case Status::kConfigType: return "configuration value has the wrong type";
    case Status::kConfigRange: return "configuration value out of range";
    case Status::kUsage: return "bad command line";
    case Status::kFaultSensor: return "sensor fault: measurement non-finite or out of range";
    case Status::kFaultDropout: return "sensor dropout: stale or missing samples";
    case Status::kFaultWatchdog: return "watchdog: tracking error beyond limit";
    case Status::kFaultSaturation: return "output saturated longer than the limit";
    case Status::kFaultEndOfTable: return "end of tables reached";
    case Status::kFaultOverrun: return "tick deadline missed";
    case Status::kFaultNonFiniteOutput: return "computed control not finite";
    case Status::kFaultReferenceDry: return "reference stream ran dry";
    case Status::kNotLoaded: return "controller has no table loaded";
  }
  return "unknown status";
}

Status Error::set(Status s, const char* fmt, ...) {
  status = s;
  std::va_list args;
  va_start(args, fmt);
  std::vsnprintf(message, sizeof message, fmt, args);
  va_end(args);
  return s;
}

char* format_shortest(char* buf, double v) {
  // Without a precision, to_chars gives the shortest form that round-trips (31 chars suffice).
  *std::to_chars(buf, buf + 31, v).ptr = '\0';
  return buf;
}

}  // namespace lqtrack
