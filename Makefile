# Every target bootstraps .venv itself, so a fresh clone needs only python3 and make.
PYTHON ?= python3
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
# npm ci writes node_modules/.package-lock.json: newer than package(-lock).json when installed
WEB_STAMP := web/node_modules/.package-lock.json

.PHONY: test demo bench lint clean web chromium

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

# the dashboard's libraries (Leaflet) from npm, served from web/node_modules by the API
web: $(WEB_STAMP)

$(WEB_STAMP): web/package.json web/package-lock.json
	command -v npm >/dev/null || (apt-get update && apt-get install -y nodejs npm)
	cd web && npm ci --no-audit --no-fund
	touch $(WEB_STAMP)

# Debian's headless browser for tests/web (Playwright drives /usr/bin/chromium)
chromium:
	command -v chromium >/dev/null || (apt-get update && apt-get install -y chromium)

lint: $(STAMP)
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .

# The store's PostgreSQL tests run against a scratch server .ci/postgres.sh starts (and
# installs with apt-get when missing); under CI a server that cannot start fails the run.
test: lint web chromium
	$(PY) -m gcs.planning.planner  # numba: compile once into its cache, not inside each test
	url="$$(bash .ci/postgres.sh)" || { [ -z "$$CI" ] || exit 1; url=""; }; \
	GCS_TEST_POSTGRES_URL="$$url" $(VENV)/bin/pytest -q; rc=$$?; \
	[ -z "$$url" ] || bash .ci/postgres.sh stop; exit $$rc

demo: $(STAMP)
	$(PY) -m gcs.planning.planner
	$(VENV)/bin/gcs demo

bench: $(STAMP)
	$(PY) -m gcs.planning.planner
	$(PY) bench/run_all.py

clean:
	rm -rf $(VENV) out web/node_modules
