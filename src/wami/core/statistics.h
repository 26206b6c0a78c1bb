// Small order statistics shared by the stages and the evaluation.
#pragma once

#include <algorithm>
#include <vector>

#include "wami/core/error.h"

namespace wami {

// Element n/2 of the sorted values (the upper of the two middle ones for even n), by partial sort of
// the copy it takes. The values must not be empty.
template <class T>
T Median(std::vector<T> values) {
  WAMI_CHECK(!values.empty());
  std::nth_element(values.begin(), values.begin() + values.size() / 2, values.end());
  return values[values.size() / 2];
}

}  // namespace wami
