# The two set-up commands of the README: `make run` and `make test`.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(PY) -m pip
DB     ?= data/demo
PRESET ?= demo
STARTER ?= data/starter
HOST   ?= 127.0.0.1
PORT   ?= 8000

.PHONY: run test venv lint test-python test-c test-asan db clean

$(VENV)/.installed: pyproject.toml setup.py clients/python/pyproject.toml clients/python/setup.py
	$(PYTHON) -m venv $(VENV)
	$(PIP) install -q --upgrade pip
	$(PIP) install -q -e clients/python[files]
	$(PIP) install -q -e .[builder,dev]
	touch $@ $(VENV)/.scan $(VENV)/.cdescribe

# The SDK's compiled describe (shapedb._cdescribe, from clients/c/src): the
# editable install builds it once; rebuild it in place when a source changes.
$(VENV)/.cdescribe: clients/python/shapedb/_cdescribe.c $(wildcard clients/c/src/*.c clients/c/src/*.h) $(VENV)/.installed
	cd clients/python && $(abspath $(PY)) setup.py -q build_ext --inplace
	touch $@

# The service's compiled index scan and match path: the editable install builds
# them once; rebuild them in place when a source changes.
$(VENV)/.scan: service/index/_scan.c service/index/_scan.h service/fastpath/_fastmatch.c $(VENV)/.installed
	$(PY) setup.py -q build_ext --inplace
	touch $@

venv: $(VENV)/.installed

# Build the default database in the foreground if it is absent or unfinished (the build resumes).
db: $(VENV)/.installed $(VENV)/.scan $(VENV)/.cdescribe
	@$(PY) -c "from store import DatabaseReader; DatabaseReader('$(DB)').close()" 2>/dev/null \
	  || $(VENV)/bin/shapedb build --preset $(PRESET) --out $(DB)

# Serve $(DB) if it is complete. Otherwise build the small starter database ($(STARTER), 17 shapes)
# and serve it at once, build $(DB) in the background (nice 19; it resumes after an interruption)
# and swap it in once it is complete and verified (docs/api.md, "Background build").
run: $(VENV)/.installed $(VENV)/.scan $(VENV)/.cdescribe
	$(VENV)/bin/shapedb serve --db $(DB) --build $(PRESET) --starter $(STARTER) --host $(HOST) --port $(PORT)

# The lint, then the C suites (release, then ASan+UBSan); pytest then also runs the C
# client against a live server and requires its build.
test: $(VENV)/.installed $(VENV)/.scan $(VENV)/.cdescribe
	$(MAKE) lint
	$(MAKE) test-c
	SHAPEDB_REQUIRE_C=1 $(MAKE) test-python
	$(MAKE) test-asan

# The lint: ruff, configured in pyproject.toml.
lint: $(VENV)/.installed
	$(VENV)/bin/ruff check .

test-python: $(VENV)/.installed $(VENV)/.scan $(VENV)/.cdescribe
	bash tests/install-test-tools.sh
	$(PY) -m pytest -q

# The service's compiled extension parses request bodies: its tests again,
# against an AddressSanitizer + UBSan build (tests/service/run-asan.sh).
test-asan: $(VENV)/.installed
	bash tests/service/run-asan.sh $(abspath $(PY))

test-c:
	bash clients/c/install-deps.sh
	bash clients/c/run-tests.sh

clean:
	rm -rf $(VENV) clients/c/build*
