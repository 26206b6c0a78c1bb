#include "wami/core/option_fields.h"

#include <gtest/gtest.h>

#include "wami/core/error.h"

namespace wami {
namespace {

struct Inner {
  double radius_m = 2.5;
  bool enabled = true;
  template <class V> void VisitFields(V& v) {
    v("radius_m", radius_m, "radius");
    v("enabled", enabled, "on/off");
  }
};
struct Outer {
  int count = 3;
  std::uint64_t seed = 7;
  std::string name = "demo";
  Inner inner;
  template <class V> void VisitFields(V& v) {
    v("count", count, "how many");
    v("seed", seed, "random seed");
    v("name", name, "a name");
    v.Section("inner", inner);
  }
};

TEST(OptionFields, ListsDottedNamesInOrder) {
  Outer o;
  auto fields = ListFields(o);
  ASSERT_EQ(fields.size(), 5u);
  EXPECT_EQ(fields[3].name, "inner.radius_m");
  EXPECT_EQ(FieldValueString(fields[3]), "2.5");
  EXPECT_EQ(FieldValueString(fields[4]), "true");
}

TEST(OptionFields, JsonRoundTripNestedAndDotted) {
  Outer o;
  auto fields = ListFields(o);
  ApplyJson(fields, nlohmann::json::parse(R"({"count": 9, "inner": {"radius_m": 4}, "inner.enabled": false})"), "cfg");
  EXPECT_EQ(o.count, 9);
  EXPECT_EQ(o.inner.radius_m, 4.0);
  EXPECT_FALSE(o.inner.enabled);
  auto j = FieldsToJson(fields);
  EXPECT_EQ(j["inner"]["radius_m"], 4.0);
  Outer copy;
  ApplyJson(ListFields(copy), nlohmann::json::parse(j.dump()), "cfg");
  EXPECT_EQ(copy.count, 9);
  EXPECT_FALSE(copy.inner.enabled);
}

TEST(OptionFields, RejectsUnknownAndMistypedNamingTheKey) {
  Outer o;
  auto fields = ListFields(o);
  try {
    ApplyJson(fields, nlohmann::json::parse(R"({"inner": {"radius": 4}})"), "sim.json");
    FAIL();
  } catch (const InvalidOption& e) {
    EXPECT_NE(std::string(e.what()).find("sim.json: unknown option 'inner.radius'"), std::string::npos);
  }
  EXPECT_THROW(ApplyJson(fields, nlohmann::json::parse(R"({"count": "many"})"), "c"), InvalidOption);
  EXPECT_THROW(ApplyJson(fields, nlohmann::json::parse(R"({"count": 2.5})"), "c"), InvalidOption);
  EXPECT_THROW(ApplyJson(fields, nlohmann::json::parse(R"({"seed": -1})"), "c"), InvalidOption);
  EXPECT_THROW(SetField(fields[3], "nan", "c"), InvalidOption);
  EXPECT_THROW(SetField(fields[4], "maybe", "c"), InvalidOption);
  SetField(fields[0], "12", "c");
  EXPECT_EQ(o.count, 12);
}

}  // namespace
}  // namespace wami
