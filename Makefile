# vsp: `make demo` and `make test` install what is missing (Debian packages, the Python package with its native
# module), then run the default simulated servo / the whole test suite.
#
# Python: the `python3` on PATH. When that interpreter is Debian's own (PEP 668 "externally managed"), vsp is
# installed into a virtual environment .venv/ instead, and python3-venv/python3-dev come from apt.

SYSTEM_PYTHON ?= python3
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
APT_PACKAGES := libvisp-dev g++ cmake make
EXTERNALLY_MANAGED := $(shell $(SYSTEM_PYTHON) -c "import os, sys, sysconfig; \
  print(int(sys.prefix == sys.base_prefix and os.path.exists(os.path.join(sysconfig.get_path('stdlib'), 'EXTERNALLY-MANAGED'))))" 2>/dev/null)

ifeq ($(EXTERNALLY_MANAGED),1)
  APT_PACKAGES += python3-venv python3-dev
  PYTHON := .venv/bin/python
  VENV := .venv/bin/python
else
  PYTHON ?= $(SYSTEM_PYTHON)
  VENV :=
endif
PIP := $(PYTHON) -m pip
STAMP := build/.vsp-installed
NATIVE := $(wildcard native/*.cpp native/*.hpp)

.PHONY: all deps install demo lint test test-debian13 bench figures clean

all: install

deps:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "apt-get install:$$missing"; \
	  $(SUDO) apt-get update -q && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -q --no-install-recommends $$missing; \
	fi

.venv/bin/python: | deps
	$(SYSTEM_PYTHON) -m venv .venv

$(STAMP): pyproject.toml CMakeLists.txt $(NATIVE) | deps $(VENV)
	$(PIP) install -q "scikit-build-core>=0.10" "pybind11>=2.11"
	$(PIP) install -q --no-build-isolation -e ".[test]"
	@mkdir -p build && touch $(STAMP)

install: deps $(STAMP)

# make demo regenerates its own out/demo.mcap (--force: the output rules refuse to replace a file otherwise)
demo: install
	$(PYTHON) -m vsp run default --out out/demo.mcap --force
	$(PYTHON) -m vsp info out/demo.mcap

# ruff (pyflakes, pycodestyle, isort, bugbear, numpy) and mypy (check_untyped_defs), both configured in pyproject.toml
lint: install
	$(PYTHON) -m ruff check vsp tests bench
	$(PYTHON) -m mypy

test: install lint
	$(PYTHON) -m pytest -q

# The same suite on Debian 13 (ViSP 3.6, GCC 14, Python 3.13) in a debootstrap chroot; root, ~10 min the first time
test-debian13:
	VSP_DEBIAN13_ROOT=$(or $(DEBIAN13_ROOT),/var/tmp/vsp-debian13) .ci/test-debian13

# docs/reproductions.md and docs/figures/: the seed papers' claims, ideal and rendered features (a few minutes)
figures: install
	$(PYTHON) -m vsp reproduce --rendered --force

clean:
	rm -rf build out .pytest_cache
