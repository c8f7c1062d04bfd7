# bake: make install | demo | report | test | test-fast | bench | examples | lint
PY ?= .venv/bin/python
BAKE ?= .venv/bin/bake
OUT ?= out

.PHONY: install demo report test test-fast bench examples lint clean

install: .venv/installed
.venv/installed: pyproject.toml
	python3 -m venv .venv
	.venv/bin/pip install -q --upgrade pip
	.venv/bin/pip install -q -e '.[test,bench,dask,report]'
	# the editable install's modules compiled once, as pip compiles a wheel's: without their .pyc
	# (PYTHONDONTWRITEBYTECODE set, a read-only checkout) every process compiles ~50 of them, ~0.1 s
	$(PY) -m compileall -q bake kernels
	$(BAKE) warmup
	touch $@

# The main job on a built-in procedural sky: nothing is downloaded.
demo: install
	mkdir -p $(OUT)
	$(BAKE) info procedural:sky
	$(BAKE) convert procedural:sky $(OUT)/sky_cross.exr --to hcross --size 256
	$(BAKE) specular procedural:sky $(OUT)/sky_specular.exr --size 128
	$(BAKE) irradiance procedural:sky $(OUT)/sky_irradiance.json --basis sh2,ambient_cube,hl2
	$(BAKE) dfg $(OUT)/dfg.exr --size 64
	$(BAKE) run configs/default.toml
	$(BAKE) preview procedural:sky $(OUT)/preview.png
	$(PY) -m bake.scene.generate two_rooms $(OUT)/two_rooms.glb --density 8
	$(BAKE) lightmap $(OUT)/two_rooms.glb $(OUT)/two_rooms_lm.exr --env procedural:sky --atlas-size 256 --format rgba32f

# What accuracy costs: every product's sweep against its exact reference (docs/report.md).
report: install
	mkdir -p $(OUT)
	$(BAKE) report --size full $(OUT)/report

# The whole suite on two pytest-xdist workers (the machine's two cores; every test is
# independent of the others and of the worker it runs on).
test: install
	$(PY) -m pytest -q -n 2 tests

# Everything but the end-to-end tests marked slow (kill-and-rerun faults, the report, the
# validators, the production error bounds), on two pytest-xdist workers; select a stage or a
# product with e.g. `$(PY) -m pytest -m writers tests`.
test-fast: install
	$(PY) -m pytest -q -n 2 -m "not slow" tests

# One target per bench/bench_<name>.py (derived: a new benchmark is one file): `make bench-rays`.
BENCHES := $(patsubst bench/bench_%.py,bench-%,$(sort $(wildcard bench/bench_*.py)))
.PHONY: $(BENCHES)
bench: $(BENCHES)
$(BENCHES): bench-%: install
	$(PY) bench/bench_$*.py

examples: install
	$(MAKE) -C examples BAKE=$(abspath $(BAKE))

lint: install
	$(PY) -m compileall -q bake kernels tests bench

clean:
	rm -rf $(OUT) build *.egg-info

# The C++ peer cmft, built outside the repo for the process benchmarks (docs/peers.md); never
# needed by the tests or .ci/run: a failed build leaves its columns "-".
.PHONY: peers
peers:
	-tools/build_cmft.sh
bench-process bench-worker_server: peers
