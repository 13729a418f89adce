# Quick start: `make demo` and `make test`; each sets up its own virtualenv on first use.
PYTHON ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
VENV_NP2 := .venv-np2
DEMO_OUT := demo_out

.PHONY: all demo test test-core bench bench-basis bench-collection bench-large bench-messy bench-blender bench-damage extension clean

all: test

# Main environment: numpy 1.26, the numpy that Blender 4.2-5.0 ships, and Blender 5.0 itself as the bpy
# module (PyPI, Python 3.11) for the add-on tests.
$(VENV)/.ready: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install -q --upgrade pip
	$(VENV)/bin/pip install -q "numpy==1.26.4" -e ".[test,demo]" "bpy==5.0.1"
	touch $@

# Second environment, numpy 2: Blender 5.1's Python 3.13 with bpy 5.1.0 running every test. The pyenv
# shim python3.13 exists but fails unless pyenv selects it, so each candidate must actually run.
# Without a Python 3.13: python3.11 + numpy 2, core tests only.
PYTHON313 ?= $(shell for p in python3.13 $(HOME)/.pyenv/versions/3.13*/bin/python3.13; do \
	"$$p" -c "" 2>/dev/null && command -v "$$p" && break; done)
PYTHON313 := $(PYTHON313)
ifneq ($(PYTHON313),)
NP2_READY := $(VENV_NP2)/.ready-bpy51
NP2_TESTS := tests
# bpy 5.1.0's metadata still says numpy<2 (numpy 1.26 has no Python 3.13 wheel) but the module is built
# against numpy 2, which Blender 5.1 ships: so bpy goes in last, without its dependencies.
$(NP2_READY): pyproject.toml
	$(PYTHON313) -m venv --clear $(VENV_NP2)
	$(VENV_NP2)/bin/pip install -q --upgrade pip
	$(VENV_NP2)/bin/pip install -q "numpy>=2" -e ".[test]" cython requests zstandard
	$(VENV_NP2)/bin/pip install -q --no-deps "bpy==5.1.0"
	touch $@
else
NP2_READY := $(VENV_NP2)/.ready
NP2_TESTS := tests/core
$(NP2_READY): pyproject.toml
	$(PYTHON) -m venv --clear $(VENV_NP2)
	$(VENV_NP2)/bin/pip install -q --upgrade pip
	$(VENV_NP2)/bin/pip install -q "numpy>=2" -e ".[test]"
	touch $@
endif

# Lint first (CI fails on it), then the tests in 2 pytest-xdist processes, one test file at a time per process:
# the tests of a tests/addon file share one bpy scene (module fixtures, stored maps) and run in file order, and
# most files build expensive module fixtures (a collection map: 40 s) that test-by-test spreading computes twice.
# BLAS single-threaded: two processes each running a 2-thread OpenBLAS on 2 cores spin against each other.
JOBS ?= 2
PYTEST_FLAGS ?= -q -n $(JOBS) --dist loadfile
PYTEST_ENV := OPENBLAS_NUM_THREADS=1

test: $(VENV)/.ready $(NP2_READY)
	$(VENV)/bin/ruff check .
	$(PYTEST_ENV) $(VENV)/bin/python -m pytest tests $(PYTEST_FLAGS)
	$(VENV_NP2)/bin/python -c "import sys, numpy; print('python', sys.version.split()[0], 'numpy', numpy.__version__)"
	@$(if $(PYTHON313),,echo "make test: no Python 3.13 (python3.13 or ~/.pyenv/versions/3.13*): the Blender 5.1 \
	add-on tests do not run; tests/core runs with numpy 2 on $(PYTHON)")
	$(PYTEST_ENV) $(VENV_NP2)/bin/python -m pytest $(NP2_TESTS) $(PYTEST_FLAGS)

test-core: $(VENV)/.ready
	$(PYTEST_ENV) $(VENV)/bin/python -m pytest tests/core $(PYTEST_FLAGS)

demo: $(VENV)/.ready
	$(VENV)/bin/python sample_scenes/make_pair.py --out $(DEMO_OUT)
	$(VENV)/bin/fmaps match $(DEMO_OUT)/source.off $(DEMO_OUT)/target.off --out $(DEMO_OUT)/match.npz \
		--point-map $(DEMO_OUT)/target_to_source.txt --truth $(DEMO_OUT)/target_to_source_truth.txt
	$(VENV)/bin/python -m fmaps_core.render $(DEMO_OUT)/source.off $(DEMO_OUT)/target.off $(DEMO_OUT)/match.npz --out $(DEMO_OUT)
	$(VENV)/bin/python sample_scenes/make_scene.py --out $(DEMO_OUT)/scene.blend
	$(VENV)/bin/python -m fmaps_addon.batch $(DEMO_OUT)/scene.blend --source Body_A --targets Body_B Body_C \
		--vertex-groups --segmentation body_part --out $(DEMO_OUT)/result.blend
	$(VENV)/bin/python sample_scenes/render_scene.py $(DEMO_OUT)/result.blend --out $(DEMO_OUT)
	@echo "demo outputs in $(DEMO_OUT)/"

# The Blender extension: one validated zip per platform in build/, made by Blender's own extension CLI
# (inside the bpy module); the scipy/trimesh wheels the manifest lists are downloaded once into wheels/.
extension: $(VENV)/.ready
	$(VENV)/bin/python tools/build_extension.py

# Benchmarks read the research meshes from DATA (never committed); pyFM runs from its own virtualenv.
DATA ?= ../shared/data
.venv-pyfm/.ready:
	$(PYTHON) -m venv .venv-pyfm
	.venv-pyfm/bin/pip install -q "pyfmaps==1.3.1"
	touch $@

bench: $(VENV)/.ready .venv-pyfm/.ready
	$(VENV)/bin/python benchmarks/faust_accuracy.py --data $(DATA)
	$(VENV)/bin/python benchmarks/improve_map.py --data $(DATA)

# §5.1 basis experiments (Figures 3 and 4) on the TOSCA cats; bases cached in bench_out/basis/cache.
bench-basis: $(VENV)/.ready
	OPENBLAS_NUM_THREADS=1 $(VENV)/bin/python benchmarks/basis_experiments.py --data $(DATA)

# The other benchmarks of the README, one target each (all read DATA, write bench_out/).
bench-collection: $(VENV)/.ready
	OPENBLAS_NUM_THREADS=1 $(VENV)/bin/python benchmarks/collection_faust.py --data $(DATA)
bench-large: $(VENV)/.ready
	$(VENV)/bin/python benchmarks/large_mesh.py --data $(DATA)
bench-messy: $(VENV)/.ready
	$(VENV)/bin/python benchmarks/laplacian_robustness.py
	$(VENV)/bin/python benchmarks/camels.py --data $(DATA)
bench-damage: $(VENV)/.ready
	OPENBLAS_NUM_THREADS=1 $(VENV)/bin/python benchmarks/damage.py --data $(DATA)
bench-blender: $(VENV)/.ready
	$(VENV)/bin/python benchmarks/data_transfer.py --data $(DATA)

clean:
	rm -rf $(VENV) $(VENV_NP2) $(DEMO_OUT) build *.egg-info
