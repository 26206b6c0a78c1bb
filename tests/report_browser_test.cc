// The run report in a real browser (headless Chromium, Debian package `chromium`): the page loads,
// every image decodes, the console shows no error, and a screenshot is kept as a CI artefact.
#include <gtest/gtest.h>
#include <sys/wait.h>

#include <cstdlib>
#include <filesystem>
#include <regex>
#include <sstream>
#include <string>

#include "wami/core/testing.h"

namespace {

namespace fs = std::filesystem;
using wami::testing::ReadBytes;
using wami::testing::TempDir;
using wami::testing::WriteBytes;

std::string Chromium() {
  for (const char* name : {"/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome"})
    if (fs::exists(name)) return name;
  return "";
}

int Shell(const std::string& cmd) {
  const int status = std::system(cmd.c_str());
  return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
}

TEST(ReportInBrowser, LoadsWithEveryImageDecodedAndNoConsoleErrors) {
  const std::string chromium = Chromium();
  if (chromium.empty()) GTEST_SKIP() << "chromium is not installed (make test installs it: scripts/debian-packages.txt)";
  TempDir dir;
  WriteBytes(dir / "sim.json", R"({"orbit": {"frames": 8, "frame_rate_hz": 0.15}})");
  ASSERT_EQ(Shell(std::string(WAMI_BINARY) + " -q run --preset test --config " + (dir / "sim.json").string() +
                  " --out " + (dir / "out").string() + " >/dev/null 2>&1"),
            0);
  const fs::path out = dir / "out";
  ASSERT_TRUE(fs::exists(out / "report.html"));
  const std::string flags = " --headless=new --no-sandbox --disable-gpu --no-first-run --hide-scrollbars"
                            " --allow-file-access-from-files --user-data-dir=" + (dir / "profile").string();

  // A probe page loads the report in a frame and lists the images that did not decode.
  WriteBytes(out / "probe.html", R"(<!DOCTYPE html><html><body>
<iframe id="r" src="report.html" width="1400" height="3000"></iframe>
<script>
document.getElementById('r').addEventListener('load', () => {
  const d = document.getElementById('r').contentDocument;
  const images = Array.from(d.images);
  const bad = images.filter(i => !i.complete || i.naturalWidth === 0).map(i => i.getAttribute('src'));
  const p = document.createElement('pre');
  p.textContent = 'PROBE title=' + d.title + ' images=' + images.length + ' bad=' + bad.length + ' ' + bad.join(',');
  document.body.appendChild(p);
});
</script></body></html>)");
  ASSERT_EQ(Shell("timeout 120 " + chromium + flags + " --virtual-time-budget=20000 --dump-dom file://" +
                  (out / "probe.html").string() + " >" + (dir / "dom.txt").string() + " 2>/dev/null"),
            0);
  const std::string dom = ReadBytes(dir / "dom.txt");
  std::smatch m;
  ASSERT_TRUE(std::regex_search(dom, m, std::regex("PROBE title=([^\\n]*) images=(\\d+) bad=(\\d+)"))) << dom;
  EXPECT_NE(m[1].str().find("wami run"), std::string::npos);
  EXPECT_GE(std::stoi(m[2]), 6);
  EXPECT_EQ(std::stoi(m[3]), 0) << dom;

  // The report itself: console messages go to the log; a screenshot is the CI artefact.
  const fs::path artefacts = fs::path(WAMI_ARTIFACT_DIR);
  fs::create_directories(artefacts);
  const fs::path shot = artefacts / "report_screenshot.png";
  ASSERT_EQ(Shell("timeout 120 " + chromium + flags + " --enable-logging=stderr --v=0 --window-size=1400,2400"
                  " --screenshot=" + shot.string() + " file://" + (out / "report.html").string() + " >/dev/null 2>" +
                  (dir / "log.txt").string()),
            0);
  EXPECT_TRUE(fs::exists(shot));
  EXPECT_GT(fs::file_size(shot), 10000u);
  const std::string log = ReadBytes(dir / "log.txt");
  std::string console_errors;
  std::istringstream lines(log);
  for (std::string line; std::getline(lines, line);)
    if (line.find("CONSOLE") != std::string::npos) console_errors += line + "\n";
  EXPECT_TRUE(console_errors.empty()) << console_errors;
}

}  // namespace
