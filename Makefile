# lftools — every target is a one-line alias of the `lftools` console script.
# `make demo` and `make test` install what they need (Debian's libusb-1.0-0 for open3d and
# chromium for the report page's browser test, a virtual environment in .venv with the
# package and its dependencies).
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
LF := $(VENV)/bin/lftools
SCENE ?= out/scenes/benchmark/scene.toml
STAMP := $(VENV)/.installed
# Debian's browser, which tests/eval/test_report_page.py drives (playwright never downloads one here).
CHROMIUM := /usr/bin/chromium
# `make demo PLAN=1`: plan the scene first (lftools plan) and bake/compress/render/verify the
# planned scene instead; TARGET_PSNR is the plan's target (README "Planning").
TARGET_PSNR ?= 33.9
PLAN_INPUT := $(SCENE)
PLANNED ?= out/scenes/planned/scene.toml
ifeq ($(PLAN),1)
override SCENE := $(PLANNED)
endif

.PHONY: setup demo test fuzz scene bake truth render verify compress table bench stability plan export corpus clean

setup: $(STAMP)

$(STAMP): pyproject.toml
	@if ! ldconfig -p | grep -q libusb-1.0.so.0; then \
	  echo "installing libusb-1.0-0 (open3d needs it)"; \
	  (apt-get install -y -q libusb-1.0-0 || (apt-get update -q && apt-get install -y -q libusb-1.0-0)); fi
	@if ! test -x $(CHROMIUM); then \
	  echo "installing chromium (the browser test of the verify page drives it through playwright)"; \
	  (apt-get install -y -q chromium || (apt-get update -q && apt-get install -y -q chromium)); fi
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -e '.[dev]'
	$(PY) -c "import open3d, h5py, OpenEXR, sklearn, constriction, playwright"
	@touch $(STAMP)

scene: setup
	$(LF) scene benchmark -o out/scenes/benchmark

ifeq ($(PLAN),1)
$(SCENE): $(PLAN_INPUT) | setup
	$(LF) plan $(PLAN_INPUT) -o out/plan.json --scene-out $(SCENE) --target-psnr $(TARGET_PSNR)
$(PLAN_INPUT): | setup
	$(LF) scene benchmark -o $(dir $(PLAN_INPUT))
else
$(SCENE): | setup
	$(LF) scene benchmark -o $(dir $(SCENE))
endif

plan: setup $(PLAN_INPUT)
	$(LF) plan $(PLAN_INPUT) -o out/plan.json --scene-out $(PLANNED) --target-psnr $(TARGET_PSNR)

bake: setup $(SCENE)
	$(LF) bake $(SCENE) -o out/fields.h5

truth: setup $(SCENE)
	$(LF) truth $(SCENE) -o out/truth

render: setup $(SCENE)
	$(LF) render out/fields.h5 $(SCENE) -o out/frames

verify: setup $(SCENE)
	$(LF) verify $(SCENE) --fields out/fields.h5 --compressed out/compressed.h5 -o out/verify --table out/table1

compress: setup
	$(LF) compress out/fields.h5 -o out/compressed.h5 --table out/table1

table: setup
	$(LF) table out/compressed.h5

# `make export EXPORT_INPUT=out/compressed.h5` exports the decoded fields instead.
EXPORT_INPUT ?= out/fields.h5
export: setup
	$(LF) export $(EXPORT_INPUT) -o out/export --models head wall

demo: setup
	$(MAKE) scene bake compress render verify

test: setup
	$(PY) -m pytest

# The structural fuzzer (tests/fuzz): at least 20,000 cases read (a few scene examples have no TOML form); counts in out/fuzz/results.json.
fuzz: setup
	LFTOOLS_FUZZ_EXAMPLES=20500 LFTOOLS_FUZZ_RESULTS=out/fuzz/results.json $(PY) -m pytest tests/fuzz -q -p no:cacheprovider

bench: setup
	$(LF) bench -o bench

stability: setup
	$(LF) stability -o out/stability

corpus: setup
	$(LF) corpus -o out/corpus

clean:
	rm -rf out
