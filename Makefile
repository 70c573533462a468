# Two entry points, both self-contained on a fresh Debian machine with Python 3.11:
#   make demo   install everything into .venv, then run the end-to-end demo
#   make test   install everything into .venv, then lint and run the test suite
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed
OUT ?= demo_out

.PHONY: demo test install sysdeps browser lint format clean

# libusb for Open3D/pyrealsense2 (both commands); chromium only for the browser test.
sysdeps:
	@FACEWASH_SKIP_BROWSER=1 bash scripts/install_system_deps.sh

browser:
	@bash scripts/install_system_deps.sh

$(STAMP): pyproject.toml
	@command -v $(PYTHON) >/dev/null 2>&1 || { echo "error: $(PYTHON) not found (facewash needs Python 3.11)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e ".[dev]"
	@touch $(STAMP)

install: sysdeps $(STAMP)

demo: install
	$(VENV)/bin/facewash demo --out $(OUT)

lint: install
	$(VENV)/bin/ruff check facewash tests bench
	$(VENV)/bin/ruff format --check facewash tests bench

format: install
	$(VENV)/bin/ruff format facewash tests bench
	$(VENV)/bin/ruff check --fix facewash tests bench

test: install browser lint
	$(PY) -m pytest

clean:
	rm -rf $(VENV) build *.egg-info
