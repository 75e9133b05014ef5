# fabflow: the two commands (`make demo`, `make test`) set everything up on a fresh machine.
#
# System packages come from apt-get (IPOPT for cyipopt, BLAS/LAPACK, libusb and GL for
# open3d); Python packages go into .venv. Every step is skipped when it is already done.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.fabflow-installed
# The package's file list. The install is a strict editable one (a tree of links to the source
# files, which static tools follow): editing a file needs nothing, a new or removed module needs
# a reinstall. The list is rewritten only when it changes, and the install stamp depends on it.
PKG_FILES := $(VENV)/.fabflow-files
SYS_PKGS := coinor-libipopt-dev liblapack-dev libblas-dev pkg-config libusb-1.0-0 libgl1 \
            libgomp1 build-essential
# The editor's browser tests drive Debian's Chromium headless (Playwright with the system
# browser; nothing is downloaded). Installed by `make test` only.
TEST_SYS_PKGS := chromium fonts-dejavu-core
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
PYTEST_ARGS ?=
# FULL=1 also runs the slow end-to-end tests.
ifeq ($(FULL),1)
  MARKERS :=
else
  MARKERS := -m "not slow"
endif

.PHONY: all setup system system-test apt demo test test-all bench serve lint clean FORCE

all: test

system:
	@$(MAKE) --no-print-directory apt PKGS="$(SYS_PKGS)"

system-test:
	@$(MAKE) --no-print-directory apt PKGS="$(TEST_SYS_PKGS)"

apt:
	@missing=""; for p in $(PKGS); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $$missing; \
	fi

$(PKG_FILES): FORCE
	@mkdir -p $(VENV)
	@find fabflow engine nodes server \( -name '*.py' -o -name '*.json' -o -path 'server/static/*' \) \
	  -not -path '*/__pycache__/*' | LC_ALL=C sort > $@.new
	@if cmp -s $@.new $@; then rm -f $@.new; else mv $@.new $@; fi

$(STAMP): pyproject.toml $(PKG_FILES) | system
	@[ -x $(BIN)/python ] || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip setuptools wheel
	$(BIN)/python -m pip install -q -e ".[test]" --config-settings editable_mode=strict
	@touch $(STAMP)

setup: system $(STAMP)

demo: setup
	$(BIN)/fabflow run graphs/frameform_stool.yaml --out out/frameform_stool --progress

test: setup system-test
	$(BIN)/python -m pytest -q $(MARKERS) $(PYTEST_ARGS)

test-all:
	$(MAKE) test FULL=1

bench: setup
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python -m bench.$$(basename $$b .py) || exit 1; done

serve: setup
	$(BIN)/fabflow serve --graphs graphs --allow-edit  # loopback only; the editor may save below graphs/

# ruff, then Pyright on import resolution only ([tool.pyright] in pyproject.toml): every
# fabflow.* import resolves through the installed package
lint: setup
	$(BIN)/ruff check .
	$(BIN)/python -m pyright --level error

clean:
	rm -rf out .pytest_cache .ruff_cache build *.egg-info $(STAMP)  # build/ holds the editable install's links
