# Two commands do the whole set-up on a fresh machine:  `make demo` and `make test`.
# Each creates the pinned virtual environment it needs on first use.
PYTHON ?= python3.11
VENV   ?= .venv
PY      = $(VENV)/bin/python
VENV42 ?= .venv-bpy42
PY42    = $(VENV42)/bin/python

.PHONY: test demo evaluate lint bench clean

$(VENV)/.installed: requirements.txt
	$(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	touch $@

# Numpy 2 line (Blender 5.1+ runs Python 3.13 with numpy 2.x): the core tests on Python 3.13 when this
# machine has it, else on $(PYTHON) with numpy 2.
PYTHON313 ?= $(firstword $(shell python3.13 -c 'import sys; print(sys.executable)' 2>/dev/null) $(wildcard /root/.pyenv/versions/3.13*/bin/python3.13) $(PYTHON))
VENV313   ?= .venv-py313
PY313      = $(VENV313)/bin/python

$(VENV313)/.installed: requirements-py313.txt
	$(PYTHON313) -m venv $(VENV313)
	$(PY313) -m pip install --quiet --disable-pip-version-check -r requirements-py313.txt
	touch $@

# Everything on bpy 5.0 (Python 3.11, numpy 1.26), the core on numpy 2, the Blender layer and the
# packaging on the oldest supported Blender (bpy 4.2 LTS).
test: $(VENV)/.installed $(VENV313)/.installed $(VENV42)/.installed
	$(PY) -m pytest -q
	$(PY313) -m pytest -q -p no:cacheprovider tests/core
	$(MAKE) --no-print-directory test-bpy42

# Transfers poses between the bundled sample bodies; writes out/demo/liedt_demo.blend and .png.
demo: $(VENV)/.installed
	$(PY) tools/demo.py out/demo

# Accuracy report and figures against Sumner and Blender's Transfer Shape Key: docs/results.md.
evaluate: $(VENV)/.installed
	$(PY) bench/evaluate.py

lint: $(VENV)/.installed
	$(PY) -m ruff check liedt_addon tests bench tools

bench: $(VENV)/.installed
	$(PY) bench/bench_core.py

clean:
	rm -rf $(VENV) $(VENV42) $(VENV313) .venv-noscipy-* wheels_cache build dist out .pytest_cache

# --- packaging (tools/build_extension.py) and the oldest supported Blender (4.2 LTS) ---------------
.PHONY: extension test-bpy42

# Extension zips for every platform: dist/liedt-<version>-<platform>.zip (SciPy wheels cached in
# wheels_cache/).
extension: $(VENV)/.installed
	$(PY) tools/build_extension.py

$(VENV42)/.installed: requirements-bpy42.txt
	$(PYTHON) -m venv $(VENV42)
	$(PY42) -m pip install --quiet --disable-pip-version-check -r requirements-bpy42.txt
	touch $@

# The bpy 4.2 module crashes (SIGSEGV) at interpreter exit once the add-on has been registered,
# after pytest has reported: hand pytest's own status back with os._exit.
test-bpy42: $(VENV42)/.installed
	$(PY42) -c "import os, sys, pytest; code = pytest.main(['-q', 'tests/blender', 'tests/packaging']); sys.stdout.flush(); sys.stderr.flush(); os._exit(int(code))"
