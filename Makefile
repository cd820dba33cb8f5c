# Horizon Nav: the commands a developer and CI run. `make help` lists them.
SHELL := /bin/bash
.DEFAULT_GOAL := help
UV ?= $(shell command -v uv 2>/dev/null || echo $(HOME)/.local/bin/uv)
RUN := $(UV) run --frozen
export HORIZON_NAV_DATA ?= $(abspath ../shared/data)

.PHONY: bench-speed bench-headings check-aarch64 ground-screenshot bench-ground bench-cold-start soak bench-plan bench-integrity help setup tools kicad gui-tools gui-test gui-check-aarch64 board-check board board-generate firmware-check demo test lint typecheck pytest bench bench-batch bench-filter bench-images bench-imu proto clean

help: ## list the targets
	@grep -E '^[a-z-]+:.*## ' $(MAKEFILE_LIST) | awk -F':.*## ' '{printf "  make %-10s %s\n", $$1, $$2}'

setup: ## install uv (if missing), the locked Python environment, and compile the kernels
	@command -v uv >/dev/null 2>&1 || [ -x "$(HOME)/.local/bin/uv" ] || { \
	  python3 -m pip --version >/dev/null 2>&1 || { \
	    echo "installing pip (Debian: python3-pip) to get uv"; \
	    if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq python3-pip; \
	    else sudo apt-get install -y -qq python3-pip; fi; }; \
	  python3 -m pip install --user --quiet uv 2>/dev/null || \
	  python3 -m pip install --user --quiet --break-system-packages uv; }
	@# Bytecode compiled here, once: where PYTHONDONTWRITEBYTECODE is set (containers, CI) every
	@# process would otherwise recompile numba's and scipy's sources on their first use (a fresh
	@# locate: 13 s -> 10 s wall, star solve 0.67 -> 0.21 s, extraction 0.63 -> 0.3 s).
	$(UV) sync --frozen --compile-bytecode
	$(RUN) python -m compileall -q -j 2 device/horizon_nav >/dev/null
	$(RUN) horizon-nav warm-up --sim  # compile once here, never inside a press (seconds when cached)

demo: setup ## the main job: press to locate on simulated hardware (built-in terrain) -> demo_out/
	$(RUN) horizon-nav demo --out demo_out

test: setup tools kicad lint typecheck pytest board gui-test gui-check-aarch64 check-aarch64 ## everything CI checks

APT_TOOLS := device-tree-compiler shellcheck openssl proj-data proj-bin
tools: ## Debian tools: dtc, fdtget, shellcheck, openssl (firmware); PROJ's EGM96 grid and cs2cs (DEM datums)
	@command -v dtc >/dev/null && command -v fdtget >/dev/null && command -v shellcheck >/dev/null \
	  && command -v openssl >/dev/null && command -v cs2cs >/dev/null \
	  && [ -f /usr/share/proj/egm96_15.gtx -o -f /usr/share/proj/us_nga_egm96_15.tif ] \
	  || { echo "installing $(APT_TOOLS)"; \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && apt-get install -y -qq $(APT_TOOLS); \
	  else sudo apt-get install -y -qq $(APT_TOOLS); fi; }

KICAD_APT := kicad kicad-symbols kicad-footprints
kicad: ## KiCad 9 (kicad-cli, pcbnew) from Debian bookworm-backports, for the carrier board
	@command -v kicad-cli >/dev/null && kicad-cli --version | grep -q '^9\.' || { \
	  echo "installing KiCad 9 from bookworm-backports (about a minute)"; \
	  SUDO=$$([ "$$(id -u)" = 0 ] || echo sudo); \
	  echo 'deb http://deb.debian.org/debian bookworm-backports main' | \
	    $$SUDO tee /etc/apt/sources.list.d/bookworm-backports.list >/dev/null; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq \
	    -t bookworm-backports --no-install-recommends $(KICAD_APT); }

board-check: setup kicad ## carrier board: ERC, DRC + schematic parity, pin map vs config and overlay
	$(RUN) pytest -q -p no:xdist tests/carrier_board

board: kicad ## carrier board fabrication outputs (Gerbers, drill, BOM, pick-and-place, PDFs -> carrier_board/out/, renders -> carrier_board/render/)
	carrier_board/tools/make_board.sh

board-generate: kicad ## regenerate the carrier board from tools/design.py (schematic; PCB by our router + Freerouting: Java 25, mvn; minutes)
	/usr/bin/python3 carrier_board/tools/generate.py

CARGO ?= $(shell command -v cargo 2>/dev/null || echo $(HOME)/.cargo/bin/cargo)
GUI_TARGET ?= $(or $(XDG_CACHE_HOME),$(HOME)/.cache)/horizon-nav/cargo-target
GUI_APT := mesa-vulkan-drivers libvulkan1 libegl-mesa0 libgl1-mesa-dri gcc-aarch64-linux-gnu

gui-tools: ## Debian packages the GUI's snapshot tests render with (software Vulkan, GL) and the aarch64 linker
	@missing=$$(for p in $(GUI_APT); do dpkg -s $$p >/dev/null 2>&1 || echo $$p; done); \
	if [ -n "$$missing" ]; then echo "installing $$missing"; \
	  if [ "$$(id -u)" = 0 ]; then apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	  else sudo apt-get install -y -qq $$missing; fi; fi

gui-test: setup gui-tools ## the on-device GUI: one debug build, cargo test (screens, snapshots, vectors, Zenoh loopback)
	cd gui && CARGO_TARGET_DIR=$(GUI_TARGET) $(CARGO) test -j 2 --locked

gui-check-aarch64: gui-tools ## cargo check for the CM4 (aarch64): fails when the target or the cross linker is missing
	@rustup target add aarch64-unknown-linux-gnu >/dev/null 2>&1 || { \
	  echo "gui-check-aarch64: rustup could not add aarch64-unknown-linux-gnu (offline? run 'rustup target add aarch64-unknown-linux-gnu' and retry)" >&2; exit 1; }
	@command -v aarch64-linux-gnu-gcc >/dev/null || { \
	  echo "gui-check-aarch64: aarch64-linux-gnu-gcc is missing: install Debian's gcc-aarch64-linux-gnu (make gui-tools)" >&2; exit 1; }
	cd gui && CC_aarch64_unknown_linux_gnu=aarch64-linux-gnu-gcc CARGO_TARGET_AARCH64_UNKNOWN_LINUX_GNU_LINKER=aarch64-linux-gnu-gcc \
	  CARGO_TARGET_DIR=$(GUI_TARGET) $(CARGO) check -j 2 --locked --target aarch64-unknown-linux-gnu --lib --bins

firmware-check: setup tools ## overlay, config.txt, units, udev, Zenoh TLS/ACL, install.sh
	$(RUN) pytest -q -p no:xdist tests/firmware tests/appliance/test_sd_notify.py

lint: setup ## ruff (style, imports, the core layer's banned imports)
	$(RUN) ruff check device tests
	$(RUN) ruff format --check device tests

typecheck: setup ## mypy --strict on horizon_nav.core, the capture machine, the ground station, warm-up, health, IMU recorder, integrity
	$(RUN) mypy

pytest: setup ## the test suite (real data from $$HORIZON_NAV_DATA)
	$(RUN) pytest -n 2 --durations=10

bench: setup ## kernel benchmarks -> BENCHMARKS.md
	$(RUN) horizon-nav bench --out BENCHMARKS.md

bench-speed: setup ## fix compute at 90 lunar and Earth sites as distributions, the sweep's worst heading -> BENCHMARKS.md
	$(RUN) horizon-nav bench --speed --out BENCHMARKS.md

bench-headings: setup ## heading advisor vs the stars' azimuth on rendered presses, demo terrain + GLD100 (about 20 min on 2 cores) -> BENCHMARKS.md
	$(RUN) horizon-nav bench --headings --out BENCHMARKS.md

bench-images: setup ## image pipeline: rendered captures located, star ID, extraction -> BENCHMARKS.md
	$(RUN) horizon-nav bench --images --out BENCHMARKS.md

GLD100 := $(HORIZON_NAV_DATA)/moon/gld100_taurus_serenitatis_18N30N_24E36E.tif
KEPLER := $(HORIZON_NAV_DATA)/moon/kepler_lola_47m_ortho.tif
TUJUNGA := $(HORIZON_NAV_DATA)/earth/srtm_bigtujunga30m_utm11.tif
BATCH := $(RUN) horizon-nav batch --no-progress --workers 2
B := bench_out
BATCH_CMDS := \
  for s in tdlt epnp sqpnp; do $(BATCH) --dem $(GLD100) --region 25 26 30 31 --runs 2500 --solver $$s --json $(B)/gld100_$$s.json --report $(B)/report_$$s; done; \
  $(BATCH) --dem $(GLD100) --region 25 26 30 31 --runs 500 --perturb-m 1000 --json $(B)/gld100_tdlt_prior1km.json; \
  $(RUN) horizon-nav dem-resample --dem $(KEPLER) --pixel-m 118 --out $(B)/kepler_118m.tif; \
  $(BATCH) --dem $(KEPLER) --map-dem $(B)/kepler_118m.tif --region 7.95 8.30 -38.18 -37.84 --runs 500 --attitude-noise-arcsec 25 --json $(B)/kepler_realistic_tdlt.json; \
  $(BATCH) --dem $(KEPLER) --map-dem $(B)/kepler_118m.tif --region 7.95 8.30 -38.18 -37.84 --runs 500 --attitude-noise-arcsec 25 --refine-attitude --json $(B)/kepler_realistic_tdlt_refine.json; \
  $(BATCH) --dem $(GLD100) --region 25 26 30 31 --runs 50 --method paper --json $(B)/gld100_paper_tdlt.json; \
  $(BATCH) --dem $(TUJUNGA) --region 34.27 34.37 -118.28 -118.02 --runs 200 --json $(B)/tujunga_tdlt.json

bench-batch: setup ## the batch analysis (about an hour on 2 cores) -> BENCHMARKS.md
	mkdir -p $(B)
	set -e; $(BATCH_CMDS)
	$(RUN) horizon-nav bench --out BENCHMARKS.md --batch $(B)/gld100_tdlt.json $(B)/gld100_epnp.json \
	  $(B)/gld100_sqpnp.json $(B)/gld100_tdlt_prior1km.json $(B)/kepler_realistic_tdlt.json \
	  $(B)/kepler_realistic_tdlt_refine.json \
	  $(B)/gld100_paper_tdlt.json $(B)/tujunga_tdlt.json \
	  --batch-command "make bench-batch  # see the Makefile: BATCH_CMDS"

# The integrity benchmark (horizon-nav integrity): realistic by default (truth = DEM + relief,
# the attitude chain, focal-length error, 0.1-0.3 px). The issue's goal is 10,000 GLD100 runs:
# make bench-integrity INTEG_RUNS=10000 (a realistic GLD100 run takes about 1-2 s on one core
# and the report's ablation runs min(N, 200) runs three more times: 2,000 runs are about 40 min
# on 2 cores; an Earth run is slower). The Earth region is computed from the SRTM file's bounds.
INTEG_RUNS ?= 2000
INTEG_EARTH_RUNS ?= 500
INTEG := $(RUN) horizon-nav integrity --no-progress --workers 2
INTEG_BENCH := $(RUN) python -m horizon_nav.batch.bench_integrity
INTEG_CMDS := \
  TUJ_REGION=$$($(INTEG_BENCH) --region-of $(TUJUNGA)); \
  $(INTEG) --dem $(GLD100) --region 25 26 30 31 --runs $(INTEG_RUNS) --json $(B)/integrity_gld100.json --report $(B)/integrity_gld100; \
  $(INTEG) --dem $(GLD100) --region 25 26 30 31 --runs $(INTEG_RUNS) --ideal --json $(B)/integrity_gld100_ideal.json; \
  for a in stars sun; do $(INTEG) --dem $(TUJUNGA) --body earth --attitude $$a --region $$TUJ_REGION --runs $(INTEG_EARTH_RUNS) --json $(B)/integrity_tujunga_$$a.json --report $(B)/integrity_tujunga_$$a; done

bench-integrity: setup ## integrity: Stanford diagram, MI, availability (GLD100 + Big Tujunga; hours on 2 cores) -> BENCHMARKS.md
	mkdir -p $(B)
	set -e; $(INTEG_CMDS)
	$(INTEG_BENCH) --out BENCHMARKS.md \
	  --results $(B)/integrity_gld100.json $(B)/integrity_gld100_ideal.json $(B)/integrity_tujunga_stars.json $(B)/integrity_tujunga_sun.json \
	  --reports $(B)/integrity_gld100 $(B)/integrity_tujunga_stars $(B)/integrity_tujunga_sun \
	  --command "make bench-integrity INTEG_RUNS=$(INTEG_RUNS) INTEG_EARTH_RUNS=$(INTEG_EARTH_RUNS)  # see the Makefile: INTEG_CMDS" \
	  --command "# e.g. $(subst $(RUN) ,,$(INTEG)) --dem GLD100.tif --region 25 26 30 31 --runs $(INTEG_RUNS) --json integrity_gld100.json --report integrity_gld100"

PLAN_VAL := $(RUN) python -m horizon_nav.planner.bench_plan --no-progress --workers 2 --validate-only --quantiles 0 0.5
bench-plan: setup ## heading advisor: predicted sigma vs Monte Carlo, advisor and 20 x 20 km map times (about 25 min on 2 cores) -> BENCHMARKS.md
	mkdir -p $(B)
	$(RUN) horizon-nav plan --no-progress --workers 2 --dem $(GLD100) --region 25.1702 25.8298 30.1346 30.8654 --step-m 500 --json $(B)/plan_map.json --report $(B)/plan_report
	set -e; for s in exact refined epnp; do $(PLAN_VAL) --set $$s --validation-json $(B)/plan_validation_$$s.json; done
	$(RUN) python -m horizon_nav.planner.bench_plan --out BENCHMARKS.md --map $(B)/plan_map.json \
	  --from-json $(B)/plan_validation_exact.json $(B)/plan_validation_refined.json $(B)/plan_validation_epnp.json \
	  --command "make bench-plan  # see the Makefile: bench-plan"

bench-cold-start: setup ## cold compile, start from the cache, a fresh clone's first make demo -> BENCHMARKS.md
	$(RUN) horizon-nav bench --cold-start --out BENCHMARKS.md

soak: setup ## 1000 presses in one device process (replayed hardware): leaks, lost captures (about 15 min)
	$(RUN) horizon-nav soak --presses 1000 --out bench_out/soak --json bench_out/soak.json

bench-imu: setup ## IMU: sky calibration Monte Carlo, the shipped part's attitude chain, stars at the horizon (about 10 min) -> BENCHMARKS.md
	$(RUN) horizon-nav bench --imu --out BENCHMARKS.md

A64 ?= $(or $(XDG_CACHE_HOME),$(HOME)/.cache)/horizon-nav/aarch64
# Core tests run under emulation: the numerical modules a press goes through (kernels,
# frames, camera, PnP, the attitude chain's pieces, the Sun), each test compiled for aarch64.
A64_TESTS := tests/core/test_frames.py tests/core/test_camera.py tests/core/test_pnp.py \
  tests/core/test_attitude_prior.py tests/core/test_sun_two_window.py tests/core/test_ekf.py
A64_PRESS := --dem $(GLD100) --map-sigma-m 0 --json
check-aarch64: setup ## the CM4's architecture: core tests and one press under qemu-aarch64, the fix against x86's -> BENCHMARKS.md
	bash device/aarch64/sysroot.sh $(A64)
	rm -rf $(A64)/press $(A64)/press_a64
	$(RUN) horizon-nav simulate --dem $(GLD100) --lat 25.5 --lon 30.5 --azimuth-deg 320 \
	  --out $(A64)/press >/dev/null
	cp -r $(A64)/press $(A64)/press_a64
	$(RUN) horizon-nav locate $(A64)/press $(A64_PRESS) >$(A64)/x86.json
	@echo "locating on aarch64 under qemu (numba compiles its kernels for aarch64 first: minutes)"
	device/aarch64/python.sh $(A64) -m horizon_nav.cli locate $(A64)/press_a64 $(A64_PRESS) \
	  >$(A64)/aarch64.json
	set -o pipefail; device/aarch64/python.sh $(A64) -m pytest -q -p no:cacheprovider \
	  -p no:xdist $(A64_TESTS) 2>&1 | tee $(A64)/pytest.log | tail -3
	$(RUN) python device/aarch64/compare.py $(A64)/x86.json $(A64)/aarch64.json \
	  --bench BENCHMARKS.md --note "core tests under qemu-aarch64 ($(notdir $(A64_TESTS))): \
	  $$(tail -1 $(A64)/pytest.log | tr -d '=')"

bench-device: setup ## presses on the sim device: per-stage compute, idle CPU/memory -> BENCHMARKS.md
	$(RUN) horizon-nav bench --device --out BENCHMARKS.md

# The README's picture of the ground station: a 90-minute EVA over GLD100 in the native viewer,
# under Xvfb (Debian's xvfb; the screen is larger than the window so the pointer is off it).
ground-screenshot: setup ## docs/ground_station.png: the ground station's viewer on a simulated EVA (needs xvfb)
	xvfb-run -a -s "-screen 0 3840x2400x24" $(RUN) python -m horizon_nav.ground.bench_ground \
	  --eva-child $(B)/ground/screenshot.rrd --hours 1.5 --plan-hours 4 --rotate-mb 0 --dem $(GLD100) \
	  --screenshot docs/ground_station.png

bench-ground: setup ## ground station: a 4-hour 3-device EVA (memory, .rrd size), loopback latency (about 5 min) -> BENCHMARKS.md
	$(RUN) python -m horizon_nav.ground.bench_ground --out BENCHMARKS.md --workdir $(B)/ground

FILTER_RUNS ?= 1000
FILTER_REAL_RUNS ?= 100
FILTER := $(RUN) horizon-nav filter-mc --no-progress --workers 2 --dem $(GLD100) --region 25 26 30 31
FILTER_CMDS := \
  for s in traverse rotation; do $(FILTER) --runs $(FILTER_REAL_RUNS) --scenario $$s --json $(B)/filter_$${s}_realistic.json --report $(B)/filter_$$s; done; \
  for s in traverse rotation; do $(FILTER) --runs $(FILTER_RUNS) --scenario $$s --ideal --json $(B)/filter_$${s}_pipeline.json; done; \
  for s in traverse rotation; do $(FILTER) --runs $(FILTER_RUNS) --scenario $$s --fixes gaussian --json $(B)/filter_$${s}_gaussian.json; done; \
  $(FILTER) --runs $(FILTER_RUNS) --scenario rotation --fixes gaussian --accel-noise 0.005 --json $(B)/filter_rotation_gaussian_q0005.json

bench-filter: setup ## the navigation filter's Monte Carlo, realistic and ideal fixes (about 3 hours on 2 cores) -> BENCHMARKS.md
	mkdir -p $(B)
	set -e; $(FILTER_CMDS)
	$(RUN) horizon-nav bench --out BENCHMARKS.md --filter $(B)/filter_traverse_realistic.json \
	  $(B)/filter_rotation_realistic.json $(B)/filter_traverse_pipeline.json \
	  $(B)/filter_rotation_pipeline.json $(B)/filter_traverse_gaussian.json \
	  $(B)/filter_rotation_gaussian.json $(B)/filter_rotation_gaussian_q0005.json \
	  --batch-command "make bench-filter FILTER_REAL_RUNS=$(FILTER_REAL_RUNS) FILTER_RUNS=$(FILTER_RUNS)  # see the Makefile: FILTER_CMDS"

proto: setup ## regenerate the Python protobuf code (horizon_nav/msgs/v1) from device/proto
	$(RUN) python -m horizon_nav.msgs.codegen

clean: ## remove caches and outputs
	rm -rf demo_out bench_out .pytest_cache .ruff_cache .mypy_cache
	find device tests -name __pycache__ -type d -prune -exec rm -rf {} +
