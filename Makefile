# Two commands: `make demo` runs the main job on the bundled defaults, `make test` runs the suite.
# Both create .venv and install everything on first use.
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo test bench beat-model addon clean

$(STAMP): pyproject.toml
	python3 -m venv $(VENV)
	$(PY) -m pip install -q -e '.[test,bench]'
	# BeatNet, a candidate tracker the beat benchmark measures (bench/beatnet.py): its wheel pins numba 0.54, which
	# librosa's numba cannot share, so it comes without its dependencies; only its network and weights are used
	$(PY) -m pip install -q --no-deps BeatNet==1.1.3
	touch $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/coactive demo-song out/demo.wav
	$(VENV)/bin/coactive dance out/demo.wav --character salamander -o out/demo.usda

# The import contracts ([tool.importlinter] in pyproject.toml), then the whole suite, slow tests
# included, on JOBS pytest-xdist workers, one file per worker so that a file's module-scoped servers
# start once. tests/conftest.py warms librosa's numba cache before the workers start.
# The quick loop while editing: $(PY) -m pytest -m "not slow" -n $(JOBS)
JOBS ?= 2

test: $(STAMP)
	$(VENV)/bin/lint-imports
	$(PY) -m pytest -q -n $(JOBS) --dist loadfile --durations=20

bench: $(STAMP)
	$(PY) -m bench

# Retrain the committed beat model (service/music/beat_model.npz) on bench/realmusic.py's train split.
# Needs Debian's fluidsynth and three soundfonts: apt-get install fluidsynth fluid-soundfont-gm timgm6mb-soundfont musescore-general-soundfont-small
# (and lmms hydrogen for `python -m bench.train_beat_model --productions 1`, and for bench_realbeats)
beat-model: $(STAMP)
	$(PY) -m bench.train_beat_model

# The Blender add-on's installable zips, one per platform, into out/addon/ (README: "The Blender add-on").
addon: $(STAMP)
	$(VENV)/bin/coactive addon --output out/addon

clean:
	rm -rf out .pytest_cache
