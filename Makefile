# vsp: `make demo` and `make test` install what is missing (Debian packages, the Python package with its native
# module), then run the default simulated servo / the whole test suite.

PYTHON ?= python3
PIP ?= $(PYTHON) -m pip
SUDO := $(shell [ "$$(id -u)" = 0 ] || echo sudo)
APT_PACKAGES := libvisp-dev g++ cmake make
STAMP := build/.vsp-installed
NATIVE := $(wildcard native/*.cpp native/*.hpp)

.PHONY: all deps install demo test bench figures clean

all: install

deps:
	@missing=""; for p in $(APT_PACKAGES); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -n "$$missing" ]; then \
	  echo "apt-get install:$$missing"; \
	  $(SUDO) apt-get update -q && DEBIAN_FRONTEND=noninteractive $(SUDO) apt-get install -y -q --no-install-recommends $$missing; \
	fi

$(STAMP): pyproject.toml CMakeLists.txt $(NATIVE) | deps
	$(PIP) install -q "scikit-build-core>=0.10" "pybind11>=2.11"
	$(PIP) install -q --no-build-isolation -e ".[test]"
	@mkdir -p build && touch $(STAMP)

install: deps $(STAMP)

demo: install
	$(PYTHON) -m vsp run default --out out/demo.mcap

test: install
	$(PYTHON) -m pytest -q

clean:
	rm -rf build out .pytest_cache
