// Small text-parsing helpers shared by the readers of text formats.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>
#include <vector>

namespace wami {

// The word starting at `p` (up to white space, at most `max_chars`), with unprintable bytes shown as
// '?', for quoting bad input in a one-line error message.
std::string PrintableWord(const char* p, const char* end, std::size_t max_chars = 12);

// Every number in `text`, separated by white space and/or `separator`. Throws FileError naming `where`
// at the first token that is not a finite number.
std::vector<double> ParseNumbers(const std::string& where, std::string_view text, char separator = ' ');

// `text` with its line breaks turned into spaces, for a value written on one comment line (a WKT).
std::string OnOneLine(std::string text);

}  // namespace wami
