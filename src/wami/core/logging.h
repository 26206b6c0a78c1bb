// Logging set-up for the `wami` binary: spdlog to stderr, level from -v/-q.
#pragma once

namespace wami {

// verbosity: -1 quiet (warnings and errors only), 0 normal (info), 1 debug, 2 trace.
void ConfigureLogging(int verbosity);

}  // namespace wami
