#include "wami/core/progress.h"

#include <unistd.h>

#include <cmath>

#include "spdlog/fmt/fmt.h"

namespace wami {

namespace {
std::string FormatDuration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  if (seconds < 60) return fmt::format("{:.0f} s", seconds);
  if (seconds < 3600) return fmt::format("{}m{:02d}s", int(seconds) / 60, int(seconds) % 60);
  return fmt::format("{}h{:02d}m", int(seconds) / 3600, (int(seconds) % 3600) / 60);
}
}  // namespace

Progress::Progress(std::string label, std::int64_t total, std::string unit, Style style, std::FILE* out)
    : label_(std::move(label)), total_(total), unit_(std::move(unit)), style_(style), out_(out) {
  if (style_ == Style::kAuto) style_ = (out_ && ::isatty(::fileno(out_))) ? Style::kTerminal : Style::kPlain;
  if (!out_) style_ = Style::kSilent;
  start_ = last_print_ = std::chrono::steady_clock::now();
}

Progress::~Progress() { Finish(); }

std::string Progress::FormatLine(const std::string& label, std::int64_t done, std::int64_t total,
                                 const std::string& unit, double elapsed_s) {
  const double rate = elapsed_s > 0 ? done / elapsed_s : 0.0;
  std::string line = fmt::format("{}  {}/{} {}", label, done, total, unit);
  if (total > 0) line += fmt::format(" ({:.0f}%)", 100.0 * done / total);
  line += rate >= 100 ? fmt::format("  {:.0f} {}/s", rate, unit) : fmt::format("  {:.3g} {}/s", rate, unit);
  if (done < total && rate > 0) line += "  ETA " + FormatDuration((total - done) / rate);
  if (done >= total) line += "  in " + FormatDuration(elapsed_s);
  return line;
}

void Progress::Advance(std::int64_t count) {
  done_.fetch_add(count);
  MaybePrint(false);
}

void Progress::MaybePrint(bool force) {
  if (style_ == Style::kSilent) return;
  const auto now = std::chrono::steady_clock::now();
  std::unique_lock lock(print_mutex_, std::try_to_lock);
  if (!lock.owns_lock() && !force) return;
  if (!lock.owns_lock()) lock.lock();
  const std::int64_t done = done_.load();
  const double elapsed = std::chrono::duration<double>(now - start_).count();
  if (style_ == Style::kTerminal) {
    if (!force && now - last_print_ < std::chrono::milliseconds(100)) return;
    std::fprintf(out_, "\r\033[K%s", FormatLine(label_, done, total_, unit_, elapsed).c_str());
    if (force) std::fputc('\n', out_);
    std::fflush(out_);
  } else {
    // Plain logs: one line per 10 % or every 10 s, whichever comes first.
    const int decile = total_ > 0 ? static_cast<int>(10 * done / total_) : 0;
    if (!force && decile <= last_plain_decile_ && now - last_print_ < std::chrono::seconds(10)) return;
    if (force && done == last_plain_done_ && done == total_) return;  // the 100 % line is already out
    last_plain_decile_ = decile;
    last_plain_done_ = done;
    std::fprintf(out_, "%s\n", FormatLine(label_, done, total_, unit_, elapsed).c_str());
    std::fflush(out_);
  }
  last_print_ = now;
}

void Progress::Finish() {
  if (finished_) return;
  finished_ = true;
  MaybePrint(true);
}

}  // namespace wami
