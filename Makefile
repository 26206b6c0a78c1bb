# The two entry points of README.md. Each installs the Debian packages it needs (only those missing),
# configures once, builds incrementally, then runs.
BUILD_DIR ?= build
JOBS ?= $(shell nproc)
DEMO_OUT ?= demo-out

.PHONY: demo test build deps bench clean

deps:
	@bash scripts/install-deps.sh

$(BUILD_DIR)/build.ninja: | deps
	cmake -S . -B $(BUILD_DIR) -G Ninja -DCMAKE_BUILD_TYPE=Release

build: deps $(BUILD_DIR)/build.ninja
	cmake --build $(BUILD_DIR) -j $(JOBS)

SHARED_DATA ?= ../shared/data
# Until `wami run` lands (issue #10): simulate the demo collection with its truth, then summarise it and
# the real sample data with `wami info`.
demo: build
	@mkdir -p $(DEMO_OUT)
	$(BUILD_DIR)/bin/wami simulate --preset demo --out $(DEMO_OUT)/sim > $(DEMO_OUT)/simulate.json
	@$(BUILD_DIR)/bin/wami info $(DEMO_OUT)/sim
	@if [ -d $(SHARED_DATA) ]; then \
	  $(BUILD_DIR)/bin/wami info --no-stats $(SHARED_DATA)/lidar/autzen_trim.las $(SHARED_DATA)/clif2007/jpg/000000-100006.jpg; \
	else echo "($(SHARED_DATA) is absent: no real data to summarise)"; fi
	@echo
	@echo "wami demo: simulated collection in $(DEMO_OUT)/sim (dataset.json, frames/, reference/, truth/);"
	@echo "pictures in $(DEMO_OUT)/sim/quicklook/, timings in $(DEMO_OUT)/simulate.json. The stages after"
	@echo "simulate (calibrate ... detect, 'wami run' with its HTML report) are not built yet."

test: build
	cd $(BUILD_DIR) && ctest --output-on-failure -j $(JOBS)

bench: build
	$(BUILD_DIR)/bin/wami_bench_las --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
	$(BUILD_DIR)/bin/wami_bench_render --benchmark_min_time=1 --benchmark_repetitions=5 --benchmark_report_aggregates_only=true

clean:
	rm -rf $(BUILD_DIR)
