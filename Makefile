# One entry point for every developer task. `make test` is the README's test
# command and what .ci/run calls; it sets up what the tests need itself: the
# virtual environment, the system's Chromium for the browser tests and the C++
# client's toolchain (both installed with apt-get when run as root), and PostgreSQL (the machine's server on
# 127.0.0.1:5432, or a private cluster the tests make from the installed server
# binaries; the fault tests always use their own).
PYTHON ?= python3
VENV   ?= .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# The service alone (what `make serve` needs): no test, lint or browser tools.
SERVE_STAMP := $(VENV)/.installed-service
HOST   ?= 127.0.0.1
PORT   ?= 8000

.PHONY: install lock browser cpp test lint typecheck pytest serve bench fuzz load smoke openapi docs clean

install: $(STAMP)

# The dev venv: the project editable with every extra, the service's set pinned by
# requirements.lock (the library alone is `pip install .`; extras service, postgres,
# report, ros, dev).
$(STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c requirements.lock -e '.[dev]'
	touch $(STAMP) $(SERVE_STAMP)

# The service's venv: the project editable with the service (and PostgreSQL driver) only,
# pinned by requirements.lock; the dev venv above holds it too.
$(SERVE_STAMP): pyproject.toml requirements.lock
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c requirements.lock -e '.[service,postgres]'
	touch $(SERVE_STAMP)

# Re-pin requirements.lock from a clean venv of the service's dependency set.
lock:
	rm -rf $(VENV)-lock && $(PYTHON) -m venv $(VENV)-lock
	$(VENV)-lock/bin/python -m pip install --quiet --upgrade pip
	$(VENV)-lock/bin/python -m pip install --quiet '.[service,postgres]'
	{ sed -n '/^#/p' requirements.lock; $(VENV)-lock/bin/pip freeze --exclude undistort; } > requirements.lock.new
	mv requirements.lock.new requirements.lock && rm -rf $(VENV)-lock

test: $(STAMP) browser cpp lint typecheck pytest

# Chromium for tests/e2e (see tools/ensure-browser.sh: installs it as root, else says what to do).
browser:
	@bash tools/ensure-browser.sh

# CMake, g++, OpenCV and libcurl for clients/cpp and its tests (tools/ensure-cpp.sh: installs
# them as root, else fails saying what to install).
cpp:
	@bash tools/ensure-cpp.sh

lint: $(STAMP)
	$(BIN)/ruff check calib service tests bench docker tools
	$(BIN)/ruff format --check calib service tests bench docker tools

typecheck: $(STAMP)
	$(BIN)/mypy

pytest: $(STAMP)
	$(BIN)/pytest $(PYTEST_ARGS)

# The service on http://$(HOST):$(PORT) (make serve PORT=8080 HOST=127.0.0.1), SQLite in ./data.
serve: $(SERVE_STAMP)
	$(BIN)/undistort serve --host $(HOST) --port $(PORT)

# Benchmarks: ratios against OpenCV / in-process baselines, written to docs/benchmarks.md.
bench: $(STAMP)
	$(BIN)/python -m bench

# The long schemathesis run against a real server (the test command runs a short one).
fuzz: $(STAMP)
	$(BIN)/python -m bench.fuzz

# A bounded mixed load on loopback against 2 workers; results in docs/benchmarks.md.
load: $(STAMP)
	$(BIN)/python -m bench.load

# Build the container with podman and exercise it over HTTP (needs root; see docker/).
smoke: $(STAMP)
	bash docker/smoke-test.sh

# Regenerate openapi.yaml after changing the HTTP API (a test compares it with the app).
openapi: $(STAMP)
	$(BIN)/python -m service.openapi > openapi.yaml

# Rewrite the settings table of docs/deployment.md from service/settings.py (a test compares them).
docs: $(STAMP)
	$(BIN)/python -m tools.settings_doc --write docs/deployment.md

clean:
	rm -rf $(VENV) .pytest_cache .mypy_cache .ruff_cache
