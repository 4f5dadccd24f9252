# lumirig: `make test` and `make demo` work from a clean clone on a fresh Debian machine.
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# Headless OpenGL for pyrender: Mesa's llvmpipe through EGL; Chromium for the report tests.
SYS_PKGS := libegl1 libegl-mesa0 libgl1-mesa-dri libgl1 libopengl0 chromium
export PYOPENGL_PLATFORM := egl

.PHONY: test test-slow demo lint venv system-deps bench wheel-check clean mutate listed-bugs

system-deps:
	@missing=$$(for p in $(SYS_PKGS); do dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages: $$missing"; \
	  sudo=$$([ "$$(id -u)" = 0 ] || echo sudo); \
	  $$sudo apt-get update -q && \
	  DEBIAN_FRONTEND=noninteractive $$sudo apt-get install -y -q --no-install-recommends $$missing; \
	fi

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $@

venv: system-deps $(STAMP)

lint: venv
	$(BIN)/ruff check .
	$(BIN)/lint-imports

# One pytest worker per core of the CI machine; a module's tests share a worker (and its
# module-scoped captures).
WORKERS ?= 2

test: lint
	$(BIN)/pytest -n $(WORKERS) --dist loadfile

test-slow: venv
	$(BIN)/pytest -n $(WORKERS) --dist loadfile -m slow

# Mutation testing of one module against chosen tests (docs/mutation.md), e.g.
# make mutate MODULE=calibration/check.py TESTS=tests/test_check_compare.py
mutate: venv
	@[ -x $(BIN)/cosmic-ray ] || $(BIN)/pip install -q -e '.[mutation]'
	.ci/mutate $(MODULE) $(TESTS)

# Issue #28's listed bugs, each applied alone, against the tests that catch it (docs/mutation.md)
listed-bugs: venv
	.ci/listed-bugs $(BUGS)

demo: venv
	$(BIN)/lumirig demo

# Benchmarks that judge a demo's output (their usage names DEMO_OUT) run with DEMO=DIR.
bench: venv
	@for b in bench/[!_]*.py; do \
	  args=""; \
	  if grep -q DEMO_OUT $$b; then \
	    if [ -z "$(DEMO)" ]; then echo "== $$b: skipped (give DEMO=a lumirig demo's --out)"; continue; fi; \
	    args="$(DEMO)"; \
	  fi; \
	  echo "== $$b $$args"; $(BIN)/python $$b $$args || exit 1; \
	done

wheel-check: venv
	$(BIN)/python -m build --wheel --outdir /tmp/lumirig-wheel . >/dev/null
	$(BIN)/python -c "import sys, zipfile, glob; \
	  w = sorted(glob.glob('/tmp/lumirig-wheel/lumirig-*.whl'))[-1]; \
	  tops = {n.split('/')[0] for n in zipfile.ZipFile(w).namelist() if '.dist-info' not in n}; \
	  print(w, sorted(tops)); sys.exit(tops != {'rig', 'calibration', 'reconstruct', 'sim'})"

clean:
	rm -rf $(VENV) build *.egg-info .pytest_cache .ruff_cache .import_linter_cache
