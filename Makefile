# Two commands from nothing: `make train` (the main job, small default) and `make test`.
# Both create or reuse the virtualenv in $(VENV) and install what they need.
PYTHON ?= python3
VENV ?= .venv
PY := $(VENV)/bin/python
# The torch wheel is pinned in the set-up path: torch==2.13.0 is the CPU build on the reference
# machine. A CUDA user installs their own torch build into $(VENV) first, or overrides TORCH.
TORCH ?= torch==2.13.0
# Where pip looks for that torch: empty is pip's default index (the reference machine's registry
# serves the CPU wheel); elsewhere point it at PyTorch's CPU or CUDA index, e.g.
# `make train TORCH_INDEX=https://download.pytorch.org/whl/cpu`.
TORCH_INDEX ?=
STAMP := $(VENV)/.dexpour-ti-installed
BACKEND ?= taichi-cpu

.PHONY: install test test-fast train train-pure demo bench tables spheres clean

$(STAMP): pyproject.toml
	@echo "[setup] virtualenv $(VENV) (the first install fills about 2.5 GB and takes minutes)"
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	@$(PY) -c "import torch" 2>/dev/null && echo "[setup] torch already installed" || { \
	  echo "[setup] installing $(TORCH)$(if $(TORCH_INDEX), from $(TORCH_INDEX))"; \
	  $(PY) -m pip install --quiet "$(TORCH)" $(if $(TORCH_INDEX),--index-url $(TORCH_INDEX)); }
	@echo "[setup] installing dexpour-ti and its dependencies (taichi, pin, stable-baselines3, ...)"
	$(PY) -m pip install --quiet -e ".[dev]"
	touch $(STAMP)
	@echo "[setup] done"

install: $(STAMP)

# The tests run in $(TEST_WORKERS) processes (pytest-xdist), each taking whole test files: compiling
# kernels, most of a cold suite, runs on one core per process. TEST_WORKERS=0 runs them in this process.
TEST_WORKERS ?= 2
PYTEST := $(PY) -m pytest -q $(if $(filter 0,$(TEST_WORKERS)),,-n $(TEST_WORKERS) --dist loadfile)

test: $(STAMP)
	$(PYTEST)

# The inner loop: the suite without the tests marked slow (whole episodes, training runs, the grasp,
# robustness and fluid scenes) or render (GGUI).
test-fast: $(STAMP)
	$(PYTEST) -m "not slow and not render"

# The main job on a small default, about 6 minutes on 2 cores with an empty kernel cache: behaviour cloning from 16 scripted-expert
# episodes + one DAgger round, then 50 PPO iterations (the `quick` preset's 16 envs); it pours
# (README). Leaves runs/ppo/quick/ with policy_best.pt, policy.pt, checkpoints, progress.csv,
# TensorBoard logs and reward.png, and prints the commands that evaluate and render it.
# `make train-pure` is the paper's method (pure PPO, below); the paper's scale is `--preset paper` on
# a GPU; see README for the rest.
train: $(STAMP)
	@echo "[train] behaviour cloning (16 expert episodes, 1 DAgger round) + 50 PPO iterations, proxies, about 6 min on 2 cores with an empty kernel cache"
	$(PY) train/ppo.py --preset quick --demos 16 --dagger-rounds 1 --ablation full --iterations 50 --seed 1 \
	  --backend $(BACKEND) --run-dir runs/ppo/quick --overwrite

# The paper's method, pure PPO (no demonstration, no expert), as README's pure-PPO table ran it: the
# `cpu` preset (64 envs), synergy actions, proxies, fills drawn from 0.3-0.7, 110 minutes of wall time
# (its bar counts them). Leaves runs/ppo/pure/ as `make train` does.
train-pure: $(STAMP)
	@echo "[train] pure PPO (no demonstrations), synergy actions, proxies, 110 min on 2 cores"
	$(PY) train/ppo.py --preset cpu --iterations 5200 --action-mode synergy --grasp-shaping lambda \
	  --curriculum-by competence --grip-log-std-init -1.0 --max-minutes 110 --seed 2 \
	  --backend $(BACKEND) --run-dir runs/ppo/pure --overwrite

# The scripted expert: its pour evaluated on the task (proxies) and rendered in fluid.
demo: $(STAMP)
	$(PY) train/eval.py --policy expert --liquid proxy --fill 0.7 --episodes 2 --num-envs 2 --backend $(BACKEND) --json runs/eval_expert_proxy.json
	$(PY) viz/render.py --policy expert --liquid fluid --fill 0.7 --backend $(BACKEND) --out runs/render/expert_fluid

bench: $(STAMP)
	$(PY) bench/kinematics.py --backend $(BACKEND) --num-envs 4096 --json runs/bench_kinematics.json

# The paper's Tables II and III on this machine (hours: README): the seven reward configurations x two
# seeds trained by pure PPO (synergy actions) on proxies, then full_curriculum trained on the coarsest
# PBF fluid, every run evaluated in fluid at 70 %; two one-CPU runs at a time on a local Ray. Started
# again, each sweep resumes its unfinished runs.
TABLES_ARGS := --preset cpu --method synergy --iterations 1000 --seeds 0,1 --eval-episodes 20 --eval-num-envs 20 \
  --cpus-per-run 1 --backend $(BACKEND)
tables: $(STAMP)
	$(PY) train/ablate.py $(TABLES_ARGS) --out runs/ablation_table2
	$(PY) train/ablate.py $(TABLES_ARGS) --configs full_curriculum --train-liquid fluid --fluid-particles 32 \
	  --out runs/table3_fluid
	$(PY) train/table3.py --proxy runs/ablation_table2 --fluid runs/table3_fluid --out runs/table3

# Regenerate robots/franka_allegro/ (URDF, sphere model, fit report) from example-robot-data.
spheres: $(STAMP)
	$(PY) robots/generate.py

clean:
	rm -rf $(VENV) runs .pytest_cache
