#include "wami/core/text.h"

#include <gtest/gtest.h>

#include "wami/core/error.h"

namespace wami {
namespace {

TEST(Text, ParsesNumbersWithSeparators) {
  EXPECT_EQ(ParseNumbers("f", "1, 2.5,-3e2\n 4", ','), (std::vector<double>{1, 2.5, -300, 4}));
  EXPECT_EQ(ParseNumbers("f", "  1 2\t3\r\n"), (std::vector<double>{1, 2, 3}));
  EXPECT_TRUE(ParseNumbers("f", "").empty());
}

TEST(Text, BadTokensGiveOneLineErrorsNamingTheFile) {
  for (const char* bad : {"1 2 zz", "1 2.5x 3", "1 nan", "1 1e999", "1 \x01\x02\n"}) {
    try {
      ParseNumbers("the/file.txt", bad);
      ADD_FAILURE() << "no error for " << bad;
    } catch (const FileError& e) {
      const std::string what = e.what();
      EXPECT_EQ(what.rfind("the/file.txt: ", 0), 0u) << what;
      EXPECT_EQ(what.find('\n'), std::string::npos) << what;
    }
  }
}

TEST(Text, PrintableWordStopsAtSpaceAndMasksControlBytes) {
  const std::string s = "ab\x01" "cd ef";
  EXPECT_EQ(PrintableWord(s.data(), s.data() + s.size()), "ab?cd");
  EXPECT_EQ(PrintableWord(s.data(), s.data() + s.size(), 2), "ab");
}

}  // namespace
}  // namespace wami

namespace wami {
namespace {

TEST(Text, OnOneLineReplacesLineBreaks) { EXPECT_EQ(OnOneLine("PROJCRS[\"a\",\r\n  ID[1]]"), "PROJCRS[\"a\",    ID[1]]"); }

}  // namespace
}  // namespace wami
