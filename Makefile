# One command each: the first run creates .venv and installs the pinned requirements.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

BLENDER := .venv-blender/.installed

.PHONY: setup run test lint bench bench-accuracy clean

$(STAMP): requirements.txt requirements-data.txt
	test -x $(PY) || python3.11 -m venv $(VENV) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --disable-pip-version-check -r requirements.txt
	$(PY) -m pip install --quiet --disable-pip-version-check --no-deps -r requirements-data.txt
	touch $(STAMP)

setup: $(STAMP)

# Blender (bpy) for the BVH import test; a venv of its own
$(BLENDER): requirements-blender.txt
	test -x .venv-blender/bin/python || python3.11 -m venv .venv-blender
	.venv-blender/bin/python -m pip install --quiet --disable-pip-version-check -r requirements-blender.txt
	touch $(BLENDER)

# make run ARGS="source:=camera"  (here the browser preview is on, and the fake actor plays in real time,
# 10 s, so there is something to watch; RUN_ARGS= runs it lossless, as fast as it goes, without preview)
RUN_ARGS ?= preview:=8765 realtime:=true
run: $(STAMP)
	$(PY) -m launch full_body.yaml $(RUN_ARGS) $(ARGS)

test: $(STAMP) $(BLENDER)
	$(PY) -m ruff check .
	$(PY) -m pytest -q $(PYTEST_ARGS)

lint: $(STAMP)
	$(PY) -m ruff check .

bench: $(STAMP)
	$(PY) -m bench $(ARGS)

bench-accuracy: $(STAMP)
	$(PY) -m bench accuracy $(ARGS)

clean:
	rm -rf runs .pytest_cache
