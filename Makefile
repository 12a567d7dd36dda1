# mrs-cosim: the two entry points for a newcomer are `make demo` and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: test demo venv clean fmu bench native reproduce

NATIVE_SRC := setup.py dynamics/native_build.py $(wildcard dynamics/*.c dynamics/*.h controller_service/*.c)

# pip install -e . builds the native libraries (setup.py); a C file edited later is rebuilt by
# make native (and by make test, which depends on it).
$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[test,sweep]'
	touch $(STAMP)

venv: $(STAMP)

native: $(STAMP) $(NATIVE_SRC)
	$(BIN)/python setup.py --quiet build_ext --inplace

fmu: $(STAMP) native
	$(BIN)/mrs fmu build

test: $(STAMP) native
	$(BIN)/python -m pytest -q

demo: $(STAMP) native
	$(BIN)/mrs demo --out runs/demo

bench: $(STAMP)
	@fail=0; for b in benchmarks/*.py; do echo "== $$b"; $(BIN)/python $$b || fail=1; done; exit $$fail

# every sweep of docs/REPRODUCTION.md (run or resumed on Dask), its data in docs/reproduction/data, the report
# and its figures rebuilt from that data. Refuses a dirty tree. Options: REPRODUCE="--quick --in-process
# --workers 2 --allow-dirty" (mrs report reproduction --help).
REPRODUCE ?=
reproduce: $(STAMP)
	$(BIN)/mrs report reproduction --run $(REPRODUCE)

clean:
	rm -rf build runs .pytest_cache
