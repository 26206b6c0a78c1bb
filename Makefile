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
# Until `wami run` lands (issue #10), the demo summarises the real sample data with `wami info`.
demo: build
	@echo "wami demo: 'wami run --preset demo' (simulate -> calibrate -> reconstruct -> texture ->"
	@echo "georegister -> evaluate -> detect, with an HTML report) is not built yet; it will run here."
	@echo "For now: summaries of the real sample data in $(SHARED_DATA)."
	@if [ -d $(SHARED_DATA) ]; then \
	  $(BUILD_DIR)/bin/wami info --no-stats $(SHARED_DATA)/lidar/autzen_trim.las $(SHARED_DATA)/autzen/autzen.jpg \
	    $(SHARED_DATA)/clif2007/jpg/000000-100006.jpg $(SHARED_DATA)/clif2007/pos/000000-100006.txt; \
	else echo "($(SHARED_DATA) is absent: nothing to summarise)"; fi

test: build
	cd $(BUILD_DIR) && ctest --output-on-failure -j $(JOBS)

bench: build
	$(BUILD_DIR)/bin/wami_bench_las --benchmark_repetitions=5 --benchmark_report_aggregates_only=true

clean:
	rm -rf $(BUILD_DIR)
