# The two commands a lab needs: `make run` (the paper's evaluation on the simulated plant) and `make test`;
# `make` alone builds.
BUILD_DIR ?= build
JOBS ?= $(shell nproc)
CONFIG ?= configs/sim.yaml
OUT ?= results

# ccache where it is installed: a clean clone (CI) then reuses the objects of earlier builds. Paths below this
# folder are hashed relative to it, so a clone in another folder hits the same entries.
CCACHE_FLAG = $(if $(shell command -v ccache),-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
export CCACHE_BASEDIR ?= $(CURDIR)

.PHONY: all deps configure build run test bench clean format sanitize fuzz soak package

# `make` alone builds everything (after installing missing packages).
all: build

deps:
	@bash scripts/install-deps.sh

configure: deps
	@cmake -S . -B $(BUILD_DIR) -DCMAKE_BUILD_TYPE=Release -DAERO2_WERROR=ON $(CCACHE_FLAG) >/dev/null

build: configure
	@cmake --build $(BUILD_DIR) -j$(JOBS)

# `make run` builds only the program it runs (the test suite is half of the objects: make test builds it).
run: configure
	@cmake --build $(BUILD_DIR) -j$(JOBS) --target aero2-eval
	$(BUILD_DIR)/bin/aero2-eval --config $(CONFIG) --controller all --out $(OUT)

test: build
	ctest --test-dir $(BUILD_DIR) --output-on-failure -j$(JOBS)

# The test suite built with ASan+UBSan (GCC) in its own folder; not part of `make test` (it takes much longer:
# docs/reliability.md). Warnings stay warnings: the sanitizers' instrumentation trips GCC's flow analysis.
# LeakSanitizer skips only the leaks listed in tests/sanitize/lsan.supp (process-lifetime caches inside
# uninstrumented system libraries, each entry says why); the environment reaches every child process,
# Slurm jobs included (sbatch exports it).
SANITIZE_DIR ?= build-sanitize
SANITIZE_FLAGS = -fsanitize=address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer
sanitize: deps
	@cmake -S . -B $(SANITIZE_DIR) -DCMAKE_BUILD_TYPE=RelWithDebInfo -DAERO2_WERROR=OFF $(CCACHE_FLAG) \
	  -DCMAKE_CXX_FLAGS="$(SANITIZE_FLAGS)" -DCMAKE_C_FLAGS="$(SANITIZE_FLAGS)" \
	  -DCMAKE_EXE_LINKER_FLAGS="$(SANITIZE_FLAGS)" -DCMAKE_SHARED_LINKER_FLAGS="$(SANITIZE_FLAGS)" >/dev/null
	@cmake --build $(SANITIZE_DIR) -j$(JOBS)
	ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
	  LSAN_OPTIONS=suppressions=$(CURDIR)/tests/sanitize/lsan.supp \
	  ctest --test-dir $(SANITIZE_DIR) --output-on-failure -j$(JOBS)

# libFuzzer on every parser of hostile input (clang); FUZZ_SECONDS per target.
FUZZ_SECONDS ?= 60
fuzz:
	bash scripts/fuzz.sh $(FUZZ_SECONDS)

# The daemon under load for SOAK_SECONDS, then the checks (docs/reliability.md).
SOAK_SECONDS ?= 3600
soak: build
	bash scripts/soak.sh $(SOAK_SECONDS)

bench: build
	bash scripts/bench.sh

# The Debian package for one bench: a tree configured for /usr and /etc (the unit's ExecStart and the configs
# are where Debian puts them), then CPack (scripts/package.sh). BENCH_CONFIG: the configuration the unit
# starts, /etc/aero2/$(BENCH_CONFIG).yaml; USB_ID: the Aero 2's id from lsusb (vvvv:pppp), for the udev rule
# and the packaged aero2.yaml, or `none`. Result: $(DEB_DIR)/aero2_<version>_<arch>.deb (docs/bench.md §10).
DEB_DIR ?= build-deb
BENCH_CONFIG ?= aero2
USB_ID ?=
package: deps
	@bash scripts/package.sh $(DEB_DIR) $(BENCH_CONFIG) "$(USB_ID)" $(JOBS)

format:
	@git ls-files '*.cpp' '*.hpp' | xargs clang-format -i

clean:
	rm -rf $(BUILD_DIR)
