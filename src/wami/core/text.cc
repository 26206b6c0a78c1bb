#include "wami/core/text.h"

#include <cctype>
#include <charconv>
#include <cmath>

#include "spdlog/fmt/fmt.h"
#include "wami/core/error.h"

namespace wami {

std::string PrintableWord(const char* p, const char* end, std::size_t max_chars) {
  std::string word;
  for (; p < end && word.size() < max_chars && !std::isspace(static_cast<unsigned char>(*p)); ++p)
    word.push_back(std::isprint(static_cast<unsigned char>(*p)) ? *p : '?');
  return word;
}

std::vector<double> ParseNumbers(const std::string& where, std::string_view text, char separator) {
  std::vector<double> out;
  const char* p = text.data();
  const char* end = p + text.size();
  while (p < end) {
    while (p < end && (std::isspace(static_cast<unsigned char>(*p)) || *p == separator)) ++p;
    if (p >= end) break;
    double v = 0;
    const auto r = std::from_chars(p, end, v);
    const bool ends_token = r.ptr == end || std::isspace(static_cast<unsigned char>(*r.ptr)) || *r.ptr == separator;
    if (r.ec != std::errc() || !ends_token)
      throw FileError(where, fmt::format("expected a number at byte {}, found '{}'", p - text.data(), PrintableWord(p, end)));
    if (!std::isfinite(v)) throw FileError(where, fmt::format("non-finite number at byte {}", p - text.data()));
    out.push_back(v);
    p = r.ptr;
  }
  return out;
}

std::string OnOneLine(std::string text) {
  for (char& c : text)
    if (c == '\n' || c == '\r') c = ' ';
  return text;
}

}  // namespace wami
