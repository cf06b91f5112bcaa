"""train/eval.py: the JSON of the task issue from a short random-policy run; bad input refused."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # (make test-fast leaves these out)

ROOT = Path(__file__).resolve().parents[2]


def _eval_module():
    spec = importlib.util.spec_from_file_location("dexpour_eval", ROOT / "train" / "eval.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_random_policy_json(tmp_path):
    """The command line's JSON: the metrics, the command that made it and its provenance (commit,
    backend, library versions)."""
    ev = _eval_module()
    argv = ["--policy", "random", "--liquid", "proxy", "--fill", "0.5", "--episodes", "3", "--num-envs", "2",
            "--seed", "0", "--num-spheres", "1", "--episode-seconds", "0.1", "--json", str(tmp_path / "e.json")]
    assert ev.main(argv) == 0
    out = json.loads((tmp_path / "e.json").read_text())
    assert out["command"] == ["train/eval.py", *argv]
    assert out["provenance"]["backend"] == "taichi-cpu" and out["provenance"]["versions"]["taichi"]
    commit = out["provenance"]["commit"]  # (a tree with uncommitted changes says so: "+dirty")
    assert commit is None or len(commit.removesuffix("+dirty")) == 40
    for key in ("policy", "liquid", "fill", "episodes", "transfer_efficiency", "spilled_fraction", "align_success",
                "grasp_success", "rmse_cup_acc", "mean_episode_steps", "per_episode"):
        assert key in out, key
    assert out["episodes"] == 3 and len(out["per_episode"]["transfer_efficiency"]) == 3
    assert out["mean_episode_steps"] == 6  # 0.1 s at 60 Hz: each episode hit the time limit
    assert out["transfer_efficiency"] == 0.0  # random flailing pours nothing in 0.1 s
    assert out["gate_mu"] == 0.0 and out["gate_v"] == 0.0 and out["fallen"] == 0.0  # nor grasps, lifts, topples
    assert len(out["per_episode"]["sum_p_hand_cup_dist"]) == 3 and max(out["per_episode"]["sum_p_hand_cup_dist"]) < 0
    json.dumps(out)  # serialisable


@pytest.mark.parametrize("kwargs, message", [({"policy": "expret"}, "unknown policy"),
                                             ({"liquid": "water"}, "unknown liquid"),
                                             ({"fill": 1.2}, "fill level")])
def test_bad_input_is_refused(kwargs, message):
    ev = _eval_module()
    args = {"policy": "random", "liquid": "proxy", "fill": 0.5, "episodes": 1, "num_envs": 1, "seed": 0} | kwargs
    with pytest.raises(ValueError, match=message):
        ev.evaluate(**args, progress=False)
