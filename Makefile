# Two commands do the whole set-up on a fresh machine: `make demo` and `make test`.
# Each creates the pinned virtual environments it needs on first use (README, "Two commands"; details in docs/development.md).
#
# Test matrix = the Blender releases users run today, one venv per bpy module, each bpy installed once:
#   .venv-bpy42  bpy 4.2.23 (oldest supported 4.2 LTS), Python 3.11, numpy 1.26  Blender layer, CLI, packaging
#   .venv-bpy45  bpy 4.5.17 (newest 4.5 LTS),          Python 3.11, numpy 1.26  everything; dev venv
#   .venv-bpy53  bpy 5.3.1  (newest 5.x),              Python 3.13, numpy 2.5   all but tests/batch, bench, tools
# The development venv (ruff, benches, demo, evaluation, extension build) is .venv-bpy45.

.PHONY: test test-bpy42 test-bpy45 test-bpy53 pythons demo evaluate lint bench bench-batch extension install clean

# --- prerequisites: Python 3.11 and 3.13, found, never assumed -------------------------------------
# On PATH as python3.11 / python3.13, else through pyenv, else given: make PYTHON313=/path/to/python3.13
find-python = $(shell { python$(1) -c 'import sys; print(sys.executable)' || PYENV_VERSION=$(1) pyenv which python$(1); } 2>/dev/null | head -n 1)
ifeq ($(origin PYTHON311),undefined)
PYTHON311 := $(call find-python,3.11)
endif
ifeq ($(origin PYTHON313),undefined)
PYTHON313 := $(call find-python,3.13)
endif

# $(call need-python,<interpreter>,<version>): one line saying how to get it when it is missing.
need-python = @"$(1)" -c 'import sys; sys.exit(sys.version_info[:2] != tuple(map(int, "$(2)".split("."))))' 2>/dev/null \
	|| { echo "make: Python $(2) not found (tried python$(2) on PATH and pyenv); install it (e.g. 'pyenv install $(2)') or pass PYTHON$(subst .,,$(2))=/path/to/python$(2)" >&2; exit 1; }

pythons:
	$(call need-python,$(PYTHON311),3.11)
	$(call need-python,$(PYTHON313),3.13)

# --- virtual environments ----------------------------------------------------------------------------
# One wheel folder for every venv and the extension build (its SciPy wheels are the same files):
# each wheel is downloaded once, and a venv is rebuilt without the network. pip's own HTTP cache
# is not relied on (some indexes and proxies forbid caching).
WHEELS := wheels_cache
VENV42 := .venv-bpy42
VENV45 := .venv-bpy45
VENV53 := .venv-bpy53
PY42   := $(VENV42)/bin/python
PY45   := $(VENV45)/bin/python
PY53   := $(VENV53)/bin/python
DEV_PY := $(PY45)
PIP_INSTALL = -m pip install --quiet --disable-pip-version-check --no-index --find-links $(WHEELS)
PIP_DOWNLOAD = -m pip download --quiet --disable-pip-version-check --dest $(WHEELS)
# pip install . offline: the pinned build backend in wheels_cache/ (tests/packaging needs it too).
# Defined before the test rules, whose prerequisites make expands as it reads them.
SETUPTOOLS_WHEEL := $(WHEELS)/setuptools-84.2.1-py3-none-any.whl
# The checkout on the venv's path (what an editable install does), so that
# `<venv>/bin/python -m liedt_addon ...` runs from any folder.
ON_PATH = -c 'import os, sysconfig; open(os.path.join(sysconfig.get_paths()["purelib"], "liedt-checkout.pth"), "w").write(os.getcwd() + "\n")'

# $(call venv,<dir>,<requirements>,<base python>,<version>): the rule that builds one venv.
define venv
$(1)/.installed: $(2)
	$$(call need-python,$(3),$(4))
	"$(3)" -m venv --clear $(1)
	$(1)/bin/python $$(PIP_DOWNLOAD) -r $(2)
	$(1)/bin/python $$(PIP_INSTALL) -r $(2)
	$(1)/bin/python $$(ON_PATH)
	touch $$@
endef
$(eval $(call venv,$(VENV42),requirements-bpy42.txt,$(PYTHON311),3.11))
$(eval $(call venv,$(VENV45),requirements-bpy45.txt,$(PYTHON311),3.11))
$(eval $(call venv,$(VENV53),requirements-bpy53.txt,$(PYTHON313),3.13))
# The development venv also carries the batch runner's Dask (requirements-bpy45.txt includes it).
$(VENV45)/.installed: requirements-batch.txt

# --- tests -----------------------------------------------------------------------------------------
# Each suite prints its wall time and ends with pytest's own status (tests/conftest.py explains the
# exit of the 4.2/4.5 bpy modules).
timed = t0=$$(date +%s); $(2); status=$$?; echo "$(1): $$(( $$(date +%s) - t0 )) s, pytest status $$status"; exit $$status

# Everything in CI (.ci/run). Both interpreters are checked first, so a missing one fails at once.
test: pythons
	@$(MAKE) --no-print-directory test-bpy45 test-bpy53 test-bpy42

test-bpy45: $(VENV45)/.installed $(SETUPTOOLS_WHEEL)
	@$(call timed,bpy 4.5.17 / Python 3.11 / numpy 1.26 (all tests),$(PY45) -m pytest -q -p no:cacheprovider)

# The batch runner (Dask), the benches, the demo and bench/evaluate.py are run with the development
# venv (4.5) only, and tested there.
test-bpy53: $(VENV53)/.installed $(SETUPTOOLS_WHEEL)
	@$(call timed,bpy 5.3.1 / Python 3.13 / numpy 2.5 (all but the batch runner and the development tools),$(PY53) -m pytest -q -p no:cacheprovider --ignore=tests/batch --ignore=tests/bench --ignore=tests/tools)

# The core, and the tests marked bpy_independent (the build tool, pip install), are the same code on
# the same Python 3.11 and numpy 1.26 as in the 4.5 run.
test-bpy42: $(VENV42)/.installed $(SETUPTOOLS_WHEEL)
	@$(call timed,bpy 4.2.23 / Python 3.11 / numpy 1.26 (Blender layer + command line + packaging),$(PY42) -m pytest -q -p no:cacheprovider -m "not bpy_independent" tests/blender tests/cli tests/packaging)

# --- development (the bpy 4.5 LTS venv) ------------------------------------------------------------
# Transfers poses between the bundled sample bodies; writes out/demo/liedt_demo.blend and .png.
demo: $(VENV45)/.installed
	$(DEV_PY) tools/demo.py out/demo

# Accuracy report and figures against Sumner and Blender's Transfer Shape Key: docs/results.md.
evaluate: $(VENV45)/.installed
	$(DEV_PY) bench/evaluate.py

lint: $(VENV45)/.installed
	$(DEV_PY) -m ruff check liedt_addon tests bench tools

bench: $(VENV45)/.installed
	$(DEV_PY) bench/bench_core.py

# Throughput of `liedt batch` (Dask) against one `liedt bake` process per job.
bench-batch: $(VENV45)/.installed
	$(DEV_PY) bench/bench_batch.py

# Extension zips: dist/liedt-<version>-<platform>.zip, every platform or one
# (make extension PLATFORM=linux-x64). Needs only Python 3.11 and pip: the script downloads that
# platform's wheels into wheels_cache/ (validated by Blender's own tool when run from a bpy venv).
extension:
	$(call need-python,$(PYTHON311),3.11)
	"$(PYTHON311)" tools/build_extension.py $(if $(PLATFORM),--platform $(PLATFORM))

$(SETUPTOOLS_WHEEL):
	$(call need-python,$(PYTHON311),3.11)
	"$(PYTHON311)" $(PIP_DOWNLOAD) --no-deps --only-binary=:all: setuptools==84.2.1

# The core and the command line into the current Python environment (numpy, SciPy, qdldl,
# cholespy, threadpoolctl from PyPI): what a researcher runs; ".[batch]" adds Dask.
install: $(SETUPTOOLS_WHEEL)
	python3 -m pip install --find-links $(WHEELS) .

clean:
	rm -rf $(VENV42) $(VENV45) $(VENV53) .venv-py313 .venv-noscipy-* wheels_cache build dist out .pytest_cache
