// Exit codes of lqtrack-controller, the same table as the lqtrack CLI's (docs/exit-codes.md).
#pragma once

namespace lqtrack {

constexpr int kExitOk = 0;
constexpr int kExitBadInput = 2;  // a flag, PLANT.toml or table was refused; nothing ran
constexpr int kExitFault = 3;     // the run faulted: the controller went to its safe state
constexpr int kExitIo = 4;        // an output (log, stdout) could not be written
constexpr int kExitSignal = 128;  // + the signal number

}  // namespace lqtrack
