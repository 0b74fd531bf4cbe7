# lifelike: two commands do everything on a fresh machine: `make demo` and `make test`.
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
PIP := $(PY) -m pip
PHOTO ?=
OUT ?= demo-out
ANNY := anny==0.6.2

.PHONY: demo test bench venv js clean fuzz

# The virtualenv is rebuilt when pyproject.toml changes.
$(VENV)/.installed: pyproject.toml
	@command -v $(PYTHON) >/dev/null || { echo "error: $(PYTHON) not found; install Python 3.11 (e.g. 'apt-get install python3.11 python3.11-venv')" >&2; exit 2; }
	$(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --upgrade pip==25.3
	$(PIP) install --quiet -e '.[dev]'
	# anny ships the default expression template's data (CC0); its code needs torch, which we never import.
	$(PIP) install --quiet --no-deps $(ANNY)
	touch $@

venv: $(VENV)/.installed

# What only the tests need: the fuzzer, the Dask back-end, Blender as a Python module (bpy).
$(VENV)/.test-extras: $(VENV)/.installed
	$(PIP) install --quiet -e '.[dev,fuzz,dask,blender]'
	$(PIP) install --quiet --no-deps $(ANNY)
	touch $@

# three.js (viewer), gltf-validator and playwright-core (tests), pinned in package.json / package-lock.json.
node_modules/.installed: package.json package-lock.json
	@command -v npm >/dev/null || { echo "error: npm not found; install Node.js 20 ('apt-get install nodejs npm')" >&2; exit 2; }
	npm ci --no-audit --no-fund --loglevel=error
	touch $@

js: node_modules/.installed

demo: venv js
	$(VENV)/bin/lifelike demo $(if $(PHOTO),--photo "$(PHOTO)") -o $(OUT) --force

test: $(VENV)/.test-extras js
	$(PY) -m pytest -q

# Every benchmark prints its table and writes JSON into benchmarks/results/.
BENCHMARKS := coarse render export wrinkles_synthetic wrinkles_real hair_synthetic hair_detection hair_real \
              expressions video_sfm performance batch pipeline head_wrap
bench: $(VENV)/.test-extras js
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

clean:
	rm -rf $(VENV) node_modules demo-out fuzz-out .pytest_cache
