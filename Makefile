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
# `wami run --preset demo`: simulate the demo collection (kept with its truth under $(DEMO_OUT)/sim), run
# every stage built so far, write the report. A second `make demo` recomputes nothing that is up to date.
demo: build
	$(BUILD_DIR)/bin/wami run --preset demo --out $(DEMO_OUT) > /dev/null
	@echo
	@echo "wami demo: report in $(DEMO_OUT)/report.html (pictures in $(DEMO_OUT)/report_files/), summary in"
	@echo "$(DEMO_OUT)/summary.json, the simulated collection and its truth in $(DEMO_OUT)/sim/."

test: build
	cd $(BUILD_DIR) && ctest --output-on-failure -j $(JOBS)

bench: build
	$(BUILD_DIR)/bin/wami_bench_las --benchmark_repetitions=5 --benchmark_report_aggregates_only=true
	$(BUILD_DIR)/bin/wami_bench_render --benchmark_min_time=1 --benchmark_repetitions=5 --benchmark_report_aggregates_only=true

clean:
	rm -rf $(BUILD_DIR)
