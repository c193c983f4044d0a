# Two commands set up everything: `make run` and `make test`. Each first installs the Debian
# packages the app and its tests need (only those missing, with sudo only when not root), then
# builds .venv when it is missing or older than pyproject.toml. torch is pinned first: on this kind
# of machine pip takes that exact release from a local CPU wheel, while a looser spec would pull a
# multi-GB CUDA build.
PY := .venv/bin/python
STAMP := .venv/.installed
DATA_DIR ?= data
# Debian package -> the program of it that we run (a glob; checked each time, so a package removed
# later is reinstalled). A directory is not enough: postgresql-client creates /usr/lib/postgresql
# without the server. The tests also start a throwaway PostgreSQL server.
SYSTEM_PACKAGES := chromium:/usr/bin/chromium
test: SYSTEM_PACKAGES += postgresql:/usr/lib/postgresql/*/bin/initdb
lint: SYSTEM_PACKAGES += npm:/usr/bin/npm

.PHONY: run test test-fast lint docs format bench bench-load screenshots example-data system-packages

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv .venv
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet torch==2.13.0
	$(PY) -m pip install --quiet -e '.[dev,postgres,cluster,docs]'
	touch $(STAMP)

# ESLint for the web UI, from npm at the versions webui/package-lock.json pins (lint only: the UI
# itself has no build step and no dependencies).
ESLINT := webui/node_modules/.installed
$(ESLINT): webui/package.json webui/package-lock.json
	cd webui && npm ci --no-audit --no-fund --loglevel=error
	touch $@

system-packages:
	@missing=""; for entry in $(SYSTEM_PACKAGES); do \
	    set -- $${entry#*:}; [ -x "$$1" ] || missing="$$missing $${entry%%:*}"; \
	done; \
	if [ -n "$$missing" ]; then \
	    sudo=$$([ "$$(id -u)" -eq 0 ] || echo sudo); \
	    echo "system packages missing:$$missing; installing them with apt-get"; \
	    $$sudo apt-get update -qq && $$sudo env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $$missing; \
	fi

run: system-packages $(STAMP)
	.venv/bin/teachbench serve --example --data-dir $(DATA_DIR)

test: system-packages $(STAMP)
	$(PY) -m pytest -q -n 2 -m "not slow" --durations=25
	$(PY) -m pytest -q -m slow || [ $$? -eq 5 ]

# The inner loop, while thinking: no browser, no PostgreSQL, nothing trained, no robots or servers
# in processes of their own, no fuzzing (the tests' marks: pyproject.toml). CI runs them all (make test).
test-fast: $(STAMP)
	$(PY) -m pytest -q -n 2 -m "not slow and not browser and not postgres and not trains and not live and not fuzz"

lint: system-packages $(STAMP) $(ESLINT)
	.venv/bin/ruff check .
	.venv/bin/ruff format --check .
	.venv/bin/lint-imports
	.venv/bin/mypy
	cd webui && npx --no-install eslint js
	$(MAKE) --no-print-directory docs

# The documentation site, into site/: strict, so a broken link, a page missing from the nav or an
# unknown marker of docs/hooks.py fails it (and with it `make lint`).
docs: $(STAMP)
	NO_MKDOCS_2_WARNING=1 .venv/bin/mkdocs build --strict --quiet --site-dir site

format: $(STAMP)
	.venv/bin/ruff check --fix .
	.venv/bin/ruff format .

bench: $(STAMP)
	$(PY) -m bench

# 50 clients for 30 s of a lab's request mix against a server it starts on a temporary data dir
# (LOAD_CLIENTS=… LOAD_SECONDS=… to change them).
LOAD_CLIENTS ?= 50
LOAD_SECONDS ?= 30
bench-load: $(STAMP)
	$(PY) -m bench.load --clients $(LOAD_CLIENTS) --seconds $(LOAD_SECONDS)

screenshots: system-packages $(STAMP)
	$(PY) -m bench.screenshots webui/screenshots

example-data: $(STAMP)
	.venv/bin/teachbench example-data --out storage/example_data
