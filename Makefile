# fabflow: the two commands (`make demo`, `make test`) set everything up on a fresh machine.
#
# System packages come from apt-get (IPOPT for cyipopt, BLAS/LAPACK, libusb and GL for
# open3d); Python packages go into .venv. Every step is skipped when it is already done.

PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.fabflow-installed
SYS_PKGS := coinor-libipopt-dev liblapack-dev libblas-dev pkg-config libusb-1.0-0 libgl1 \
            libgomp1 build-essential
SUDO   := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
PYTEST_ARGS ?=
# FULL=1 also runs the slow end-to-end tests.
ifeq ($(FULL),1)
  MARKERS :=
else
  MARKERS := -m "not slow"
endif

.PHONY: all setup system demo test test-all bench serve lint clean

all: test

system:
	@missing=""; for p in $(SYS_PKGS); do \
	  dpkg-query -W -f='$${Status}' $$p 2>/dev/null | grep -q "install ok installed" || missing="$$missing $$p"; \
	done; \
	if [ -n "$$missing" ]; then \
	  echo "installing system packages:$$missing"; \
	  $(SUDO) apt-get update -qq && \
	  DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -qq --no-install-recommends $$missing; \
	fi

$(STAMP): pyproject.toml setup.py | system
	@[ -x $(BIN)/python ] || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip setuptools wheel
	$(BIN)/python -m pip install -q -e ".[test]"
	@touch $(STAMP)

setup: system $(STAMP)

demo: setup
	$(BIN)/fabflow run graphs/frameform_stool.yaml --out out/frameform_stool --progress

test: setup
	$(BIN)/python -m pytest -q $(MARKERS) $(PYTEST_ARGS)

test-all:
	$(MAKE) test FULL=1

bench: setup
	@for b in bench/bench_*.py; do echo "== $$b"; $(BIN)/python $$b || exit 1; done

serve: setup
	$(BIN)/fabflow serve --graphs graphs

lint: setup
	$(BIN)/ruff check .

clean:
	rm -rf out .pytest_cache .ruff_cache build *.egg-info
