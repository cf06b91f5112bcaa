# Two commands from nothing: `make train` (the main job, small default) and `make test`.
# Both create or reuse the virtualenv in $(VENV) and install what they need.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# The torch wheel is pinned in the set-up path: torch==2.13.0 is the CPU build on the reference
# machine. A CUDA user installs their own torch build into $(VENV) first, or overrides TORCH.
TORCH ?= torch==2.13.0
STAMP := $(VENV)/.dexpour-ti-installed
BACKEND ?= taichi-cpu

.PHONY: install test train bench spheres clean

$(STAMP): pyproject.toml
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -c "import torch" 2>/dev/null || $(PY) -m pip install --quiet "$(TORCH)"
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)

install: $(STAMP)

test: $(STAMP)
	$(PY) -m pytest -q

# The trainer (train/ppo.py) does not exist yet: until it does, the main job is the most complete
# pipeline there is: the robot model's summary, the home pose drawn to runs/robot/, the scripted
# friction grasp of the filled mug (runs/grasp/), and the scripted expert's full pour evaluated on the
# DexPour task with proxy spheres (runs/eval_expert_proxy.json). It does not train anything.
train: $(STAMP)
	@echo "NOTE: there is no trainer yet; running the robot model, the scripted grasp and the scripted expert's pour."
	$(PY) -m dexpour_ti.robot --info --backend $(BACKEND)
	$(PY) viz/plot_robot.py --backend $(BACKEND) --out runs/robot/home_pose.png
	$(PY) viz/grasp_demo.py --liquid proxy --backend $(BACKEND) --out runs/grasp
	$(PY) train/eval.py --policy expert --liquid proxy --fill 0.7 --episodes 2 --num-envs 2 --backend $(BACKEND) --json runs/eval_expert_proxy.json

bench: $(STAMP)
	$(PY) bench/kinematics.py --backend $(BACKEND) --num-envs 4096 --json runs/bench_kinematics.json

# Regenerate robots/franka_allegro/ (URDF, sphere model, fit report) from example-robot-data.
spheres: $(STAMP)
	$(PY) robots/generate.py

clean:
	rm -rf $(VENV) runs .pytest_cache
