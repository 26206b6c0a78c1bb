// Progress of long work: a live line (done/total, rate, ETA) on a terminal, plain log lines otherwise.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <mutex>
#include <string>

namespace wami {

class Progress {
 public:
  enum class Style { kAuto, kTerminal, kPlain, kSilent };

  // `unit` names what is counted ("frames", "points"). kAuto picks kTerminal when `out` is a tty.
  Progress(std::string label, std::int64_t total, std::string unit = "items", Style style = Style::kAuto,
           std::FILE* out = stderr);
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  // Thread-safe; cheap enough to call once per item.
  void Advance(std::int64_t count = 1);
  // Prints the final line (total time and mean rate). Called by the destructor if not called before.
  void Finish();

  std::int64_t done() const { return done_.load(); }
  // Formats one status line, e.g. "render  40/60 frames  12.5 frames/s  ETA 2 s". Exposed for tests.
  static std::string FormatLine(const std::string& label, std::int64_t done, std::int64_t total,
                                const std::string& unit, double elapsed_s);

 private:
  void MaybePrint(bool force);

  std::string label_;
  std::int64_t total_;
  std::string unit_;
  Style style_;
  std::FILE* out_;
  std::atomic<std::int64_t> done_{0};
  std::chrono::steady_clock::time_point start_;
  std::mutex print_mutex_;
  std::chrono::steady_clock::time_point last_print_;
  int last_plain_decile_ = 0;
  std::int64_t last_plain_done_ = -1;
  bool finished_ = false;
};

}  // namespace wami
