# Set-up and the two everyday jobs. `make demo` and `make test` create .venv when it is missing.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

$(BIN)/strawberry-synth: pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	# torch first, pinned: anything else asking for torch would pull a multi-GB CUDA build.
	$(BIN)/pip install -q torch==2.13.0
	# bpy pinned too: the render extra allows 4.2 to 5.0, the reference output's bytes are 5.0.1's
	$(BIN)/pip install -q -e '.[render,train,dev,dask,sensors]' bpy==5.0.1
	touch $@

venv: $(BIN)/strawberry-synth

demo: venv
	$(BIN)/strawberry-synth generate --out out/demo

# The trainer in a few minutes on 2 CPU cores (docs/trainer.md): 16 training and 8 held-out images, the nano model
# fitted to the 16 (an overfit demo), scored on both, predictions drawn. The variables make the test's smaller run.
DEMO ?= out/train_demo
DEMO_PY ?= $(BIN)/python
DEMO_DEPS ?= venv
DEMO_VIEWS ?= 8
DEMO_EPOCHS ?= 300
train-demo: $(DEMO_DEPS)
	$(DEMO_PY) -m generator generate --config configs/demo_train.yaml --out $(DEMO)/train --views $(DEMO_VIEWS)
	$(DEMO_PY) -m generator generate --config configs/demo_test.yaml --out $(DEMO)/test --scenes 2:3 \
	    --views $(DEMO_VIEWS)
	$(DEMO_PY) -m trainer train --dataset $(DEMO)/train --config configs/trainer_demo.yaml --epochs $(DEMO_EPOCHS) \
	    --out $(DEMO)/run --overwrite
	@echo "== the 16 training images (an overfit demo: it shows the trainer learns) =="
	$(DEMO_PY) -m trainer evaluate --dataset $(DEMO)/train --weights $(DEMO)/run/best.pt \
	    --json $(DEMO)/run/eval_train.json
	@echo "== the held-out images (a few minutes on 16 images do not generalise; see docs/training.md) =="
	$(DEMO_PY) -m trainer evaluate --dataset $(DEMO)/test --weights $(DEMO)/run/best.pt \
	    --json $(DEMO)/run/eval_test.json
	$(DEMO_PY) -m trainer predict --weights $(DEMO)/run/best.pt --source $(DEMO)/train/train_pbr/000000/rgb \
	    --K $(DEMO)/train/camera.json --out $(DEMO)/pred_train
	$(DEMO_PY) -m trainer predict --weights $(DEMO)/run/best.pt --source $(DEMO)/test/test/000002/rgb \
	    --K $(DEMO)/test/camera.json --out $(DEMO)/pred_test
	@echo "drawn predictions (boxes, axes): $(DEMO)/pred_train/*_pred.png, $(DEMO)/pred_test/*_pred.png;" \
	    "loss curve: $(DEMO)/run/loss_curve.png"

# pytest-xdist workers (a test file stays on one worker, so its module fixtures are made once).
TEST_WORKERS ?= 2

# The suite (under 10 min and 4 GB per process on 2 cores; see docs/development.md): everything but the recipes and
# the fresh-environment installs, which have targets of their own below. CI runs all three.
test: venv
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder --durations=15 \
	    -m "not install and not recipe" tests

# What a user runs, end to end, as written: every command block of the README and docs/ (tests/test_docs.py),
# `make train-demo` (smaller) and the GPU script's dry run (about 3 min).
test-recipes: venv
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder -m recipe tests

# The tests that pip-install the project into fresh environments (the base-only venv, `pre-commit try-repo`, the
# GitHub action's steps; about a minute each): CI runs them beside `make test`.
test-install: venv
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder -m install tests

# The edit loop: no Blender renders, installs, browsers or long training (about 2 min on 2 cores).
test-fast: venv
	$(BIN)/python -m pytest -q -n $(TEST_WORKERS) --dist loadfile --no-loadscope-reorder -m "not slow" tests

# The Blender version matrix (docs/blender_versions.md): a few tests per release series, each in its own venv
# (.venvs-blender/), compared with 5.0 (.venv). `make test-blender VERSION=4.2`; the default runs all three.
VERSION ?= 4.2 4.5 5.0
test-blender: venv
	.ci/blender-matrix $(VERSION)

# The fast tier with every dependency at the lowest version pyproject.toml allows (a fresh .venv-lowest/).
test-lowest:
	.ci/lowest-versions

# What a base install runs (`pip install .`: the BOP tools, no Blender, no torch), in a venv of its own: the tests
# that need neither extra (the `blender` and `torch` markers come from each test file's imports, tests/extras.py).
BASE_VENV ?= .venv-base
test-base:
	test -x $(BASE_VENV)/bin/python || $(PY) -m venv $(BASE_VENV)
	$(BASE_VENV)/bin/pip install -q . pytest pytest-timeout rtree
	$(BASE_VENV)/bin/python -m pytest -q -p no:cacheprovider -m "not blender and not torch" tests

# Lint, format, types and the import contracts, as CI checks them.
lint: venv
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .
	$(BIN)/mypy
	$(BIN)/lint-imports
	$(BIN)/python .ci/dead_code.py

# The user docs (docs/, mkdocs.yml) as CI builds them: a broken link or a page missing from the nav fails.
DOCS_SITE ?= site
docs: venv
	$(BIN)/mkdocs build --strict --site-dir $(DOCS_SITE)

.PHONY: venv demo train-demo test test-recipes test-install test-fast test-base test-blender test-lowest lint docs
