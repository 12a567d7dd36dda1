# mrs-cosim: the two entry points for a newcomer are `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test demo venv clean fmu bench bench-long native reproduce

NATIVE_SRC := setup.py dynamics/native_build.py $(wildcard dynamics/*.c dynamics/*.h controller_service/*.c controller_service/*.h cosim/*.c interfaces/*.c)

# the first time: the dependencies with pip's own progress (one line per package), then this
# project itself, editable and quietly (setuptools prints a notice box for every editable install);
# pip install -e . builds the native libraries (setup.py); a C file edited later is rebuilt by
# make native (and by make test, which depends on it).
$(STAMP): pyproject.toml
	@echo "== mrs-cosim: creating $(VENV) (first time only: a few minutes, most of it pip downloading and installing)"
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	@echo "== installing the dependencies of pyproject.toml ([project] dependencies, [test], [sweep])"
	$(BIN)/python -c "import tomllib; p = tomllib.load(open('pyproject.toml', 'rb'))['project']; \
	  print('\n'.join(p['dependencies'] + p['optional-dependencies']['test'] + p['optional-dependencies']['sweep']))" \
	  > $(VENV)/requirements.txt
	$(BIN)/pip install --progress-bar off -r $(VENV)/requirements.txt | grep -v '^Requirement already satisfied' || true
	@echo "== installing mrs-cosim itself (editable: pip install -e .) and compiling its C kernels (about a minute)"
	$(BIN)/pip install -qq --no-deps -e '.[test,sweep]'
	touch $(STAMP)

venv: $(STAMP)

# (-W: without setuptools' notice that [tool.setuptools] in pyproject.toml is "beta")
native: $(STAMP) $(NATIVE_SRC)
	$(BIN)/python -W "ignore:Support for" setup.py --quiet build_ext --inplace

fmu: $(STAMP) native
	$(BIN)/mrs fmu build

test: $(STAMP) native
	$(BIN)/python -m pytest -q

demo: $(STAMP) native
	$(BIN)/mrs demo --out runs/demo

# make bench: every benchmark in a short mode (at most 5 min in all on 2 cores; each figure is the
# short version's); make bench-long: every benchmark with its own defaults (the documented figures).
# The short arguments are in benchmarks/SHORT_MODES (a benchmark not listed there runs its defaults).
bench: $(STAMP) native
	@fail=0; t0=$$(date +%s); for b in benchmarks/*.py; do a=$$(sed -n "s/^$$(basename $$b): *//p" benchmarks/SHORT_MODES); \
	  echo "== $$b $$a"; s=$$(date +%s); $(BIN)/python $$b $$a || fail=1; echo "   ($$(( $$(date +%s) - s )) s)"; done; \
	  echo "== make bench: $$(( $$(date +%s) - t0 )) s in all"; exit $$fail

bench-long: $(STAMP) native
	@fail=0; for b in benchmarks/*.py; do echo "== $$b"; $(BIN)/python $$b || fail=1; done; exit $$fail

# every sweep of docs/REPRODUCTION.md (run or resumed on Dask), its data in docs/reproduction/data, the report
# and its figures rebuilt from that data. Refuses a dirty tree. Options: REPRODUCE="--quick --in-process
# --workers 2 --allow-dirty" (mrs report reproduction --help).
REPRODUCE ?=
reproduce: $(STAMP)
	$(BIN)/mrs report reproduction --run $(REPRODUCE)

clean:
	rm -rf build runs .pytest_cache
