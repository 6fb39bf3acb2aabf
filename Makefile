# Volray: test environments, tests, lint, demo and extension zips.
#
#   make setup      .venv     Python 3.11, bpy 5.0.1 (Blender 4.2-5.0 line), numpy 1
#   make setup-313  .venv313  Python 3.13, bpy 5.3.0 (Blender 5.1+ line),   numpy 2
#   make setup-45   .venv45   Python 3.11, bpy 4.5.18 (4.5 LTS),            numpy 1
#   make setup-42   .venv42   Python 3.11, bpy 4.2.23 (4.2 LTS),            numpy 1, Debian's pyopenvdb (as root: apt)
#   make test       the suite on .venv, without tests marked perf or heavy
#   make test-all   make test, then the same suite on .venv313, .venv45 and .venv42 (what CI runs, via .ci/run)
#   make extension  download the bundled wheels and build dist/volray-<version>-<platform>.zip
#   make test-heavy the tests marked heavy (docs/robustness.md)
#   make test-intel tests/test_intel_cpu.py in .venv-bench, which has Intel's CPU OpenCL runtime (not in CI)
#   make test-blender  the zip installed in a real Blender binary (Debian's 4.3.2 in a chroot, tools/real_blender.sh):
#                   the engine from the command line, the Rendered viewport under Xvfb; pictures in out/test-blender
#   make bench      the benchmark suite into docs/results/ (.venv-bench: VTK, matplotlib; docs/benchmarks.md)
#   make compare VOLUMES="a.nrrd b.vdb"  Volray against VTK on any volume files, into out/compare/
#   make lint | demo | clean | distclean
#
# Each environment is (re)made only when its requirements files change (a stamp file inside it).

SHELL := /bin/bash
.DEFAULT_GOAL := test

VENV := .venv
VENV313 := .venv313
VENV45 := .venv45
VENV42 := .venv42
PY := $(VENV)/bin/python
PY313 := $(VENV313)/bin/python
PYTEST_MARKERS ?= not perf and not heavy and not real_blender
PYTEST_ARGS ?=
PIP_INSTALL := -m pip install --progress-bar off --disable-pip-version-check

REQS_COMMON := requirements-extension.txt requirements-dev.txt

.PHONY: setup setup-313 setup-45 setup-42 test test-313 test-45 test-42 test-all test-heavy test-intel test-blender \
	screenshots lint demo extension clean distclean

setup: $(VENV)/.volray-setup
setup-313: $(VENV313)/.volray-setup
setup-45: $(VENV45)/.volray-setup
setup-42: $(VENV42)/.volray-setup

# $(call make_venv,DIR,X.Y,REQUIREMENTS): create DIR with Python X.Y unless it already runs that
# version, then install REQUIREMENTS (pip leaves what is already satisfied alone).
define make_venv
	@if ! $(1)/bin/python -c 'import sys; sys.exit(sys.version_info[:2] != ($(subst .,$(comma),$(2)),))' 2>/dev/null; then \
	    py=$$(tools/find_python.sh $(2)) || exit 1; \
	    echo "creating $(1) with $$py"; \
	    rm -rf $(1) && "$$py" -m venv $(1); \
	fi
	$(1)/bin/python $(PIP_INSTALL) -r $(3)
	@touch $(1)/.volray-setup
endef
comma := ,

$(VENV)/.volray-setup: requirements.txt $(REQS_COMMON)
	$(call make_venv,$(VENV),3.11,requirements.txt)

$(VENV313)/.volray-setup: requirements-313.txt $(REQS_COMMON)
	$(call make_venv,$(VENV313),3.13,requirements-313.txt)

$(VENV45)/.volray-setup: requirements-45.txt $(REQS_COMMON)
	$(call make_venv,$(VENV45),3.11,requirements-45.txt)

# Blender 4.2's wheel has no OpenVDB Python module: Debian's is linked in before the stamp is written.
$(VENV42)/.volray-setup: requirements-42.txt $(REQS_COMMON) tools/pyopenvdb_debian.sh
	@rm -f $@
	$(call make_venv,$(VENV42),3.11,requirements-42.txt)
	@rm -f $@
	tools/pyopenvdb_debian.sh $(VENV42)
	@touch $@

test: setup
	$(PY) -m pytest -m "$(PYTEST_MARKERS)" $(PYTEST_ARGS)

test-313: setup-313
	$(PY313) -m pytest -m "$(PYTEST_MARKERS)" $(PYTEST_ARGS)

# The LTS lines the manifest's blender_version_min promises (docs/compatibility.md).
test-45: setup-45
	$(VENV45)/bin/python -m pytest -m "$(PYTEST_MARKERS)" $(PYTEST_ARGS)

test-42: setup-42
	$(VENV42)/bin/python -m pytest -m "$(PYTEST_MARKERS)" $(PYTEST_ARGS)

test-all: test test-313 test-45 test-42

# The slow or memory-hungry cases (4096^2 image, 200-render soak...): docs/robustness.md lists them.
test-heavy: setup
	$(PY) -m pytest -m heavy $(PYTEST_ARGS)

test-blender: extension
	$(PY) -m pytest -m real_blender tests/real_blender $(PYTEST_ARGS)

# The docs' pictures of the real GUI, from the screenshots make test-blender grabbed.
screenshots:
	$(PY) tools/screenshots.py

lint: setup
	$(VENV)/bin/ruff check .

demo: setup
	$(PY) samples/demo.py --out out/demo

extension: setup
	$(PY) tools/build_extension.py

clean:
	rm -rf dist out .pytest_cache .ruff_cache
	find . -path ./.venv -prune -o -path ./.venv313 -prune -o -path ./.venv45 -prune -o -path ./.venv42 -prune \
	    -o -name __pycache__ -type d -prune -exec rm -rf {} +

distclean: clean
	rm -rf $(VENV) $(VENV313) $(VENV45) $(VENV42) wheels

# make bench: the benchmark suite (docs/benchmarks.md): .venv-bench (VTK, matplotlib) and docs/results/, < 30 min.
VENV_BENCH := .venv-bench
BENCH_OUT ?= docs/results
BENCH_ARGS ?=
.PHONY: bench
$(VENV_BENCH)/.volray-setup: requirements-bench.txt requirements-extension.txt requirements-intel.txt
	$(call make_venv,$(VENV_BENCH),3.11,requirements-bench.txt)

# VTK's offscreen window needs Mesa's EGL: installed with apt-get when missing and we are root, else said.
define need_egl
if ! ldconfig -p 2>/dev/null | grep -q 'libEGL_mesa'; then \
    echo "$(1): VTK's offscreen window needs Mesa's EGL (libegl1 libegl-mesa0 libgl1-mesa-dri)"; \
    if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null; then \
        apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri || \
        { apt-get update && apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri; }; \
    else echo "$(1): install them (as root) or VTK will fail"; fi; \
fi
endef

bench:
	@start=$$(date +%s); set -e; \
	$(MAKE) --no-print-directory setup $(VENV_BENCH)/.volray-setup; \
	$(call need_egl,bench); \
	$(PY) samples/bench.py --skip vtk,drivers,report --out $(BENCH_OUT) --started $$start $(BENCH_ARGS); \
	$(VENV_BENCH)/bin/python samples/bench.py --only vtk,drivers,report --out $(BENCH_OUT) --started $$start $(BENCH_ARGS); \
	echo "bench: wrote $(BENCH_OUT)/ in $$(( $$(date +%s) - start )) s"

# make compare VOLUMES="a.nrrd b.nii.gz c.vdb": Volray against VTK on any files the readers read, with the
# benchmark's matched settings (bench/compare_cli.py, docs/benchmarks.md), into $(COMPARE_OUT)/compare.{json,md}.
# It runs in .venv-bench; a .vdb is read by .venv's Python (bpy brings OpenVDB) when .venv exists.
COMPARE_OUT ?= out/compare
COMPARE_ARGS ?=
VOLUMES ?=
.PHONY: compare
compare:
	@set -e; \
	if [ -z "$(strip $(VOLUMES))" ]; then echo 'compare: give the files: make compare VOLUMES="a.nrrd b.nii.gz"' >&2; exit 2; fi; \
	$(MAKE) --no-print-directory $(VENV_BENCH)/.volray-setup; \
	$(call need_egl,compare); \
	$(VENV_BENCH)/bin/python -m bench.compare_cli $(VOLUMES) --out $(COMPARE_OUT) \
	    $$( [ -x $(PY) ] && echo --reader-python $(PY) ) $(COMPARE_ARGS)

# make match-cycles: the material model beside Cycles on eight Blender scenes (bench/match_cycles.py): Volray's
# error against Cycles' own noise, both times, and the samples Cycles needs to reach Volray's error, into
# $(MATCH_OUT)/cycles-match.{json,md} and match_*.png; then the fire scene at 1920x1080, F12 and a viewport orbit
# (bench/fire_engine.py: fire-engine.{json,md}).  It runs in .venv (bpy renders Cycles); about 20 minutes.
MATCH_OUT ?= docs/results
MATCH_ARGS ?=
.PHONY: match-cycles
match-cycles: setup
	$(PY) -m bench.match_cycles --out $(MATCH_OUT) $(MATCH_ARGS)
	$(PY) -m bench.fire_engine --out $(MATCH_OUT)

# make test-intel: tests/test_intel_cpu.py in .venv-bench, the one environment with Intel's CPU runtime, where
# its real-runtime half runs (.venv and .venv313 skip it: every variant on Intel against PoCL, at 1, 8 and 16
# lanes).  Not in .ci/run, which does not build the bench's environment; run it after touching the kernels.
test-intel: $(VENV_BENCH)/.volray-setup
	$(VENV_BENCH)/bin/python $(PIP_INSTALL) $$(grep -E '^pytest==' requirements-dev.txt)
	$(VENV_BENCH)/bin/python -m pytest tests/test_intel_cpu.py $(PYTEST_ARGS)
