#include "wami/core/robust_fit.h"
#include "wami/core/statistics.h"

#include <gtest/gtest.h>

#include <random>

namespace wami {
namespace {

TEST(FitLineRobust, RecoversTheLineThroughOneFifthOutliers) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<float> x(10, 200);
  std::normal_distribution<float> noise(0, 1.5f);
  std::vector<float> xs, ys;
  for (int i = 0; i < 5000; ++i) {
    const float a = x(rng);
    xs.push_back(a);
    ys.push_back(i % 5 == 0 ? 255.0f - a : 1.07f * a - 4.0f + noise(rng));  // every fifth: a glint or a mover
  }
  const RobustLineFit fit = FitLineRobust(xs, ys);
  ASSERT_TRUE(fit.ok);
  EXPECT_NEAR(fit.gain, 1.07, 0.005);
  EXPECT_NEAR(fit.offset, -4.0, 0.5);
  EXPECT_GT(fit.sigma, 1.4);  // the MAD of all pairs: the outliers inflate it a little
  EXPECT_LT(fit.sigma, 2.3);
  EXPECT_NEAR(double(fit.inliers) / 5000, 0.8, 0.02);
  EXPECT_FALSE(fit.inlier[0]);
}

TEST(FitLineRobust, DegenerateInputKeepsTheIdentity) {
  const RobustLineFit fit = FitLineRobust({3, 3, 3, 3}, {1, 2, 3, 4});
  EXPECT_FALSE(fit.ok);
  EXPECT_EQ(fit.gain, 1);
  EXPECT_EQ(fit.offset, 0);
}

TEST(Median, IsElementHalfWayOfTheSortedValues) {
  EXPECT_EQ(Median(std::vector<int>{5}), 5);
  EXPECT_EQ(Median(std::vector<int>{9, 1, 5}), 5);
  EXPECT_EQ(Median(std::vector<double>{4, 1, 3, 2}), 3);  // the upper middle for an even count
  std::vector<float> v = {3, 1, 2};
  Median(v);
  EXPECT_EQ(v, (std::vector<float>{3, 1, 2}));  // the caller's values are left as they were
}

}  // namespace
}  // namespace wami
