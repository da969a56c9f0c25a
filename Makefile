# Two commands: `make demo` runs the main job on the bundled defaults, `make test` runs the suite.
# Both create .venv and install everything on first use.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q -e '.[test]'
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/coactive demo-song out/demo.wav
	$(VENV)/bin/coactive dance out/demo.wav --character salamander -o out/demo.usda

test: $(STAMP)
	$(PY) -m pytest -q

bench: $(STAMP)
	$(PY) -m bench

clean:
	rm -rf out .pytest_cache
