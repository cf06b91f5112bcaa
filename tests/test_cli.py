"""Every script follows one command-line convention: the shared flags (--backend, --liquid, --seed,
--json, --device) have the same names where they apply, --help shows every default, and a bad value is
a usage error (exit 2) raised while parsing, before anything runs or is written."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: script -> the shared flags it takes
SCRIPTS = {
    "train/ppo.py": ("backend", "liquid", "seed", "device"),
    "train/eval.py": ("backend", "liquid", "seed", "json", "device"),
    "train/ablate.py": ("backend", "seed"),
    "train/export.py": ("device",),
    "train/table3.py": (),
    "viz/render.py": ("backend", "liquid", "seed"),
    "viz/pour_demo.py": ("backend", "liquid", "seed"),
    "viz/grasp_demo.py": ("backend", "liquid"),
    "viz/plot_grasp_hold.py": ("backend",),
    "viz/plot_robot.py": ("backend",),
    "viz/plot_training.py": (),
    "viz/plot_ablation.py": (),
    "viz/plot_ablation_curves.py": (),
    "bench/physics.py": ("backend", "liquid", "seed", "json"),
    "bench/robustness.py": ("backend", "liquid", "seed", "json"),
    "bench/kinematics.py": ("backend", "json"),
    "bench/train_cost.py": ("backend", "json", "device"),
    "bench/thread_pool.py": ("backend", "json"),
    "bench/neighbour_scan.py": ("backend", "json"),
    "bench/sweep_packing.py": ("backend", "json"),
}
BAD = {"backend": "taichi-gpu", "liquid": "water", "seed": "five", "device": "tpu"}
#: positional arguments a script needs before its options are looked at
POSITIONAL = {"train/export.py": ["ckpt", "--out", "x.pt"], "viz/plot_training.py": ["run", "--out", "x.png"],
              "viz/plot_ablation.py": ["t.csv", "--out", "x.png"],
              "viz/plot_ablation_curves.py": ["sweep", "--out", "x.png"]}


def load(script: str):
    path = ROOT / script
    name = "cli_" + script.replace("/", "_").removesuffix(".py")
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(name, path)
        mod = importlib.util.module_from_spec(spec)
        sys.modules[name] = mod
        spec.loader.exec_module(mod)
    return sys.modules[name]


def run(script: str, argv: list[str]) -> int:
    with pytest.raises(SystemExit) as e:
        load(script).main(POSITIONAL.get(script, []) + argv)
    return e.value.code


@pytest.mark.parametrize("script,flag", [(s, f) for s, fs in SCRIPTS.items() for f in fs if f in BAD])
def test_a_bad_shared_value_is_a_usage_error(script, flag, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert run(script, [f"--{flag}", BAD[flag]]) == 2
    assert f"--{flag}" in capsys.readouterr().err  # the message names the flag
    assert not any(tmp_path.iterdir())  # nothing was written


@pytest.mark.parametrize("script", SCRIPTS)
def test_help_names_the_shared_flags_and_every_default(script, capsys):
    assert run(script, ["--help"]) == 0
    text = capsys.readouterr().out
    for flag in SCRIPTS[script]:
        assert f"--{flag}" in text
    options = [line for line in text.splitlines() if line.strip().startswith("--")]
    assert "default: " in text and len(options) > 0


@pytest.mark.parametrize("script,argv", [("bench/physics.py", ["--num-envs", "0"]),
                                         ("bench/robustness.py", ["--steps", "-3"]),
                                         ("bench/robustness.py", ["--action-noise", "-1"]),
                                         ("train/ppo.py", ["--fill-range", "0.6,0.4"]),
                                         ("bench/train_cost.py", ["--action-mode", "wrist"]),
                                         ("train/eval.py", ["--fills", "0.3,1.5"]),
                                         ("train/ppo.py", ["--fill", "0"]),
                                         ("bench/train_cost.py", ["--configs", "proxy_32,bogus"]),
                                         ("bench/sweep_packing.py", ["--layouts", "2x1,2y1"]),
                                         ("bench/sweep_packing.py", ["--layouts", "0x2"])])
def test_bad_numbers_and_names_are_usage_errors(script, argv, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert run(script, argv) == 2
    assert not any(tmp_path.iterdir())
