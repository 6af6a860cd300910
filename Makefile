# Neucomp: two commands.  `make run` sets up on first use and runs the demo;
# `make test` sets up the same way and runs the whole suite (`make test-fast`: the
# tests marked neither slow, gl nor gui, in under a minute).
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.neucomp-installed
SYSSTAMP := $(VENV)/.neucomp-sysdeps

# Debian packages: the stack (pyrender needs libxrender1 even headless), a real
# Qt window under Xvfb, blender-data for its CC0 HDR panoramas, openexr for exrheader.
DEB_PACKAGES := libglib2.0-0 libdbus-1-3 libfontconfig1 libxkbcommon0 libgl1 libegl1 \
	libxrender1 libusb-1.0-0 xvfb xauth libxkbcommon-x11-0 libxcb-cursor0 libxcb-icccm4 \
	libxcb-image0 libxcb-keysyms1 libxcb-render-util0 libxcb-shape0 libxcb-xkb1 \
	blender-data openexr

export PYOPENGL_PLATFORM := egl
export OPENCV_IO_ENABLE_OPENEXR := 1

.PHONY: run test test-fast bench setup sysdeps constraints clean docs

# With a display the app opens on the demo; without one the default graph runs
# headless and writes out/demo (the app itself: xvfb-run -a .venv/bin/neucomp gui --demo).
run: setup
	@if [ -n "$$DISPLAY$$WAYLAND_DISPLAY" ]; then $(VENV)/bin/neucomp gui --demo; \
	else echo "No display: running the demo headless into out/demo (for the app: xvfb-run -a $(VENV)/bin/neucomp gui --demo)"; \
	$(VENV)/bin/neucomp demo --output out/demo; fi

# pytest workers (pytest-xdist): one per CPU this process may use (nproc), at most 4 (each
# loads torch, open3d and Qt); whole files to a worker so a module's fixtures (the Ray head,
# the window) start once.  TEST_WORKERS=0 runs in this process.
TEST_WORKERS ?= $(shell n=$$(nproc 2>/dev/null || echo 2); [ $$n -gt 4 ] && n=4; echo $$n)
test: setup
	QT_QPA_PLATFORM=offscreen $(PY) -m pytest -n $(TEST_WORKERS) --dist loadfile

test-fast: setup
	QT_QPA_PLATFORM=offscreen $(PY) -m pytest -m "not slow and not gl and not gui"

# The benchmarks (3 runs each, medians) against benchmarks/baseline.json: prints what got
# slower or faster past a noise-aware threshold; never fails (tools/bench_compare.py).
bench: setup
	$(PY) tools/bench_compare.py

# docs/nodes.md from the node schemas (tests/test_nodes_doc.py fails when it is out of date).
docs: setup
	NEUCOMP_NO_PLUGINS=1 $(VENV)/bin/neucomp nodes --markdown --builtin > docs/nodes.md

setup: $(STAMP)

sysdeps: $(SYSSTAMP)

$(SYSSTAMP):
	@missing=$$(for p in $(DEB_PACKAGES); do dpkg-query -W -f='$${Status}\n' $$p 2>/dev/null | grep -q 'install ok installed' || echo $$p; done); \
	if [ -n "$$missing" ]; then \
	  echo "Installing system libraries: $$missing"; \
	  if [ "$$(id -u)" = 0 ]; then SUDO=; elif command -v sudo >/dev/null && sudo -n true 2>/dev/null; then SUDO=sudo; \
	  else echo "Missing Debian packages. Run:  sudo apt-get install -y $$missing" >&2; exit 1; fi; \
	  $$SUDO apt-get update -qq && DEBIAN_FRONTEND=noninteractive $$SUDO apt-get install -y -qq $$missing; \
	fi
	@mkdir -p $(VENV) && touch $@

# constraints.txt: the exact versions tested (pyproject.toml has the compatible ranges).
$(STAMP): pyproject.toml constraints.txt $(SYSSTAMP)
	@test -x $(PY) || $(PYTHON) -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -c constraints.txt -e '.[test]'
	touch $@

# After a change of pyproject.toml is installed and tested: rewrite constraints.txt from .venv.
constraints: setup
	$(PY) tools/freeze_constraints.py

clean:
	rm -rf $(VENV) out
