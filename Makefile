# Fresh machine: `make demo` (set up + main job) or `make test` (set up + tests).
# `make prior` rebuilds the shipped priors (src/handmotion/assets/prior_*.pt) from
# generated clips and the shared Leap recordings (docs/prior.md; ~30 min, one thread).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

# The shipped priors' build: tests/test_prior_provenance.py checks that the commands
# recorded in the shipped checkpoints are these, with these default paths.
PRIOR_OUT ?= out/prior
LEAP ?= ../shared/data/real_motion/leap
PRIOR_DATA_CMD = handmotion data prepare -o $(PRIOR_OUT)/clips.npz --trajectories $(LEAP) --synth 3000 --synth-seed 0 --val-fraction 0.1 --seed 0 --overwrite
PRIOR_TRAIN_CMD = handmotion prior train --data $(PRIOR_OUT)/clips.npz -o $(PRIOR_OUT)/train --epochs 50 --batch-size 16 --latent-dim 256 --seed 0
ASSETS := src/handmotion/assets

.PHONY: venv demo test prior clean

$(STAMP): requirements.txt requirements-batch.txt requirements-mediapipe.txt requirements-test.txt constraints.txt pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q -c constraints.txt -r requirements.txt -r requirements-batch.txt -r requirements-test.txt
	$(BIN)/pip install -q --no-deps -r requirements-mediapipe.txt
	$(BIN)/pip install -q --no-deps --no-build-isolation -e .
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	$(BIN)/handmotion demo -o out/demo --overwrite

test: $(STAMP)
	$(BIN)/python -m pytest

prior: $(STAMP)
	mkdir -p $(PRIOR_OUT)
	rm -rf $(PRIOR_OUT)/train
	$(BIN)/$(PRIOR_DATA_CMD)
	OMP_NUM_THREADS=1 $(BIN)/$(PRIOR_TRAIN_CMD)
	cp $(PRIOR_OUT)/train/best.pt $(ASSETS)/prior_default.pt
	cp $(PRIOR_OUT)/train/pca.pt $(ASSETS)/prior_pca.pt
	cp $(PRIOR_OUT)/train/gmm.pt $(ASSETS)/prior_gmm.pt

clean:
	rm -rf $(VENV)
