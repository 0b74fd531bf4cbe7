# lifelike: two commands do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
PHOTO ?=
OUT ?= demo-out

.PHONY: demo test bench venv js assets wheel wheelhouse clean fuzz

# The virtualenv is rebuilt when pyproject.toml or constraints.txt changes. pyproject.toml declares
# ranges (what the code needs); constraints.txt pins every package exactly, so outputs stay
# byte-identical wherever `make` runs.
PIP_INSTALL := $(PIP) install --quiet --constraint constraints.txt
$(VENV)/.installed: pyproject.toml constraints.txt
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found; install Python 3.11 (e.g. 'apt-get install python3.11 python3.11-venv')" >&2; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip==25.3
	$(PIP_INSTALL) -e '.[dev]'
	touch $@

venv: $(VENV)/.installed

# What only the tests need: the fuzzer, the Dask and Ray back-ends, Blender as a Python module (bpy).
$(VENV)/.test-extras: $(VENV)/.installed
	$(PIP_INSTALL) -e '.[dev,fuzz,dask,ray,blender]'
	touch $@

# The data the wheel carries (generated, gitignored): the default template's CC0 files out of the
# anny wheel (pip download --no-deps; anny's code is never installed) and the viewer's three.js.
ASSETS := src/lifelike/data/anny/NOTICE src/lifelike/viewer/three/NOTICE
$(ASSETS) &: tools/build_assets.py node_modules/.installed | $(VENV)/.installed
	$(PY) tools/build_assets.py

assets: $(ASSETS)

# three.js (viewer), gltf-validator and playwright-core (tests), pinned in package.json / package-lock.json.
node_modules/.installed: package.json package-lock.json
	@command -v npm >/dev/null || { echo "error: npm not found; install Node.js 20 ('apt-get install nodejs npm')" >&2; exit 2; }
	npm ci --no-audit --no-fund --loglevel=error
	touch $@

js: node_modules/.installed

demo: venv assets
	$(VENV)/bin/lifelike demo $(if $(PHOTO),--photo "$(PHOTO)") -o $(OUT) --force

# Two workers (pytest-xdist), one test file each at a time: the suite's time budget is for a 2-core
# machine, and a file's module-scoped fixtures (the bad-input corpus, the built wheel) are built once.
TEST_WORKERS ?= 2
test: $(VENV)/.test-extras js assets
	$(PY) -m pytest -q -n $(TEST_WORKERS) --dist loadfile

# Every benchmark prints its table and writes JSON into benchmarks/results/.
BENCHMARKS := coarse render export wrinkles_synthetic wrinkles_real hair_synthetic hair_detection hair_real \
              expressions video_sfm performance batch pipeline head_wrap
bench: $(VENV)/.test-extras js assets
	mkdir -p benchmarks/results
	for b in $(BENCHMARKS); do \
	  if [ -f benchmarks/$$b.py ]; then $(PY) benchmarks/$$b.py --json benchmarks/results/$$b.json || exit 1; fi; \
	done

# Open-ended fuzzing of every file parser (fresh random seed; crash inputs land in fuzz-out/):
# add each crash input to tests/data/fuzz-corpus/ so the tests replay it forever.
FUZZ_SECONDS ?= 600
fuzz: $(VENV)/.test-extras
	mkdir -p fuzz-out/corpus && cp tests/data/fuzz-corpus/* fuzz-out/corpus/
	$(PY) fuzz/fuzz_loaders.py -max_total_time=$(FUZZ_SECONDS) -rss_limit_mb=3072 -timeout=20 \
	  -artifact_prefix=fuzz-out/ fuzz-out/corpus

# The wheel, template data and three.js inside: pip install dist/lifelike-*.whl is the whole product.
wheel: assets
	rm -rf build dist/lifelike-*.whl
	$(PIP) wheel --quiet --no-deps --wheel-dir dist .

# Every wheel the product needs, at constraints.txt's versions: the wheel test then installs offline.
wheelhouse: wheel
	$(PIP) download --quiet --dest dist/wheelhouse --constraint constraints.txt dist/lifelike-*.whl

clean:
	rm -rf $(VENV) node_modules demo-out fuzz-out .pytest_cache build dist src/lifelike/data/anny src/lifelike/viewer/three
