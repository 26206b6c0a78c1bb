#include "wami/core/progress.h"

#include <gtest/gtest.h>

#include <cstdio>
#include <string>
#include <thread>
#include <vector>

namespace wami {
namespace {

TEST(Progress, FormatLineShowsCountRateAndEta) {
  const std::string line = Progress::FormatLine("render", 40, 60, "frames", 4.0);
  EXPECT_NE(line.find("40/60 frames"), std::string::npos) << line;
  EXPECT_NE(line.find("(67%)"), std::string::npos) << line;
  EXPECT_NE(line.find("10 frames/s"), std::string::npos) << line;
  EXPECT_NE(line.find("ETA 2 s"), std::string::npos) << line;
}

TEST(Progress, FinishedLineShowsTotalTime) {
  const std::string line = Progress::FormatLine("match", 100, 100, "pairs", 125.0);
  EXPECT_NE(line.find("in 2m05s"), std::string::npos) << line;
  EXPECT_EQ(line.find("ETA"), std::string::npos) << line;
}

TEST(Progress, PlainStyleWritesWholeLinesFromManyThreads) {
  char* buffer = nullptr;
  size_t size = 0;
  std::FILE* out = open_memstream(&buffer, &size);
  {
    Progress progress("work", 1000, "items", Progress::Style::kPlain, out);
    std::vector<std::thread> threads;
    for (int t = 0; t < 4; ++t)
      threads.emplace_back([&] {
        for (int i = 0; i < 250; ++i) progress.Advance();
      });
    for (auto& th : threads) th.join();
    EXPECT_EQ(progress.done(), 1000);
  }
  std::fclose(out);
  const std::string text(buffer, size);
  free(buffer);
  EXPECT_NE(text.find("1000/1000 items"), std::string::npos) << text;
  EXPECT_EQ(text.find('\r'), std::string::npos) << "plain output must not use carriage returns";
  EXPECT_LE(std::count(text.begin(), text.end(), '\n'), 12) << text;
}

}  // namespace
}  // namespace wami
