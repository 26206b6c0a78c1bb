// Benchmark and evaluation tools: `name=value` arguments set the fields of a stage's options struct
// (the same dotted names as on the wami command line).
#pragma once

#include <string>

#include "wami/core/error.h"
#include "wami/core/option_fields.h"

namespace wami::bench {

// false when `arg` has no '='; throws InvalidOption for an unknown name or a bad value.
template <class Options>
bool SetOptionArg(Options& options, const std::string& arg) {
  const auto eq = arg.find('=');
  if (eq == std::string::npos) return false;
  for (const OptionField& f : ListFields(options))
    if (f.name == arg.substr(0, eq)) {
      SetField(f, arg.substr(eq + 1), "argument");
      return true;
    }
  throw InvalidOption("unknown option " + arg.substr(0, eq));
}

}  // namespace wami::bench
