# The two commands a lab needs: `make run` (the paper's evaluation on the simulated plant) and `make test`;
# `make` alone builds.
BUILD_DIR ?= build
JOBS ?= $(shell nproc)
CONFIG ?= configs/sim.yaml
OUT ?= results

.PHONY: all deps configure build run test bench clean format

# `make` alone builds everything (after installing missing packages).
all: build

deps:
	@bash scripts/install-deps.sh

configure: deps
	@cmake -S . -B $(BUILD_DIR) -DCMAKE_BUILD_TYPE=Release -DAERO2_WERROR=ON >/dev/null

build: configure
	@cmake --build $(BUILD_DIR) -j$(JOBS)

run: build
	$(BUILD_DIR)/bin/aero2-eval --config $(CONFIG) --controller all --out $(OUT)

test: build
	ctest --test-dir $(BUILD_DIR) --output-on-failure -j$(JOBS)

bench: build
	bash scripts/bench.sh

format:
	@git ls-files '*.cpp' '*.hpp' | xargs clang-format -i

clean:
	rm -rf $(BUILD_DIR)
