"""Training and ablation plots from small synthetic logs: files are written, stage rewards are sums of
their terms, curriculum boundaries are found, several runs overlay, a sweep's runs are found by
configuration."""

from __future__ import annotations

import csv
import json
import math

import numpy as np
import pytest

from dexpour_ti.task.config import STAGE_TERMS, TERM_NAMES
from viz import plot_ablation, plot_ablation_curves, plot_training

COLUMNS = (["iteration", "timesteps", "stage", "wall_s", "iter_s", "fps", "episodes", "lr", "kl", "episode_return",
            "episode_length", "transfer_efficiency", "spilled_fraction", "align_success", "grasp_success",
            "rmse_cup_acc", "max_cup_height", "success", "gate_lambda", "gate_mu", "gate_v", "gate_rho"]
           + [f"sum_{t}" for t in TERM_NAMES])


def write_run(path, iterations=60, boundaries=(20, 40), seed=0, preset="smoke"):
    """A run folder like train/ppo.py's: stage 1, 2, 3 split at `boundaries`; no episode every 5th iteration."""
    rng = np.random.default_rng(seed)
    path.mkdir(parents=True)
    with open(path / "progress.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for i in range(1, iterations + 1):
            stage = 1 + sum(i > b for b in boundaries)
            row = {"iteration": i, "timesteps": i * 256, "stage": stage, "wall_s": i * 2.0, "iter_s": 2.0,
                   "fps": 128.0, "lr": 5e-4, "kl": 0.01}
            if i % 5 == 0:
                row["episodes"] = 0  # episode columns stay empty
            else:
                p = i / iterations
                row.update(episodes=4, episode_return=100 * p + rng.normal(0, 5), episode_length=700,
                           transfer_efficiency=p, spilled_fraction=0.1 * (1 - p), align_success=p, grasp_success=p,
                           rmse_cup_acc=1.0, max_cup_height=0.5 * p, success=p ** 2, gate_lambda=min(1, 2 * p),
                           gate_mu=p, gate_v=p ** 1.5, gate_rho=p ** 2)
                row.update({f"sum_{t}": rng.normal(1.0, 0.1) for t in TERM_NAMES})
            w.writerow(row)
    curriculum = [{"until_iteration": b, "num_spheres": 1} for b in (*boundaries, 999)]
    (path / "config.json").write_text(json.dumps({"preset": preset, "curriculum": curriculum}))
    return path


def test_training_plot_one_run(tmp_path):
    run = write_run(tmp_path / "run_a")
    assert plot_training.main([str(run), "--out", str(tmp_path / "fig5.png")]) == 0
    for ext in ("png", "svg"):
        f = tmp_path / f"fig5.{ext}"
        assert f.is_file() and f.stat().st_size > 10_000
    cols, config = plot_training.read_run(run)
    assert plot_training.stage_boundaries(cols, config) == [21.0, 41.0]  # first iteration of stages 2, 3
    r4 = plot_training.stage_reward(cols, 4)
    expected = sum(cols[f"sum_{t}"] for t in STAGE_TERMS[4])
    assert np.allclose(r4, expected, equal_nan=True) and math.isnan(r4[4])  # iteration 5: no episode


def test_training_plot_several_runs_and_config_boundaries(tmp_path):
    a = write_run(tmp_path / "a", seed=1)
    b = write_run(tmp_path / "b", iterations=30, boundaries=(10, 20), seed=2, preset="cpu")
    paths = plot_training.plot([a, b], tmp_path / "both.png", window=3)
    assert all(p.is_file() for p in paths)
    cols, config = plot_training.read_run(b)
    del cols["stage"]  # an older log without the stage column: the config's until_iteration values
    assert plot_training.stage_boundaries(cols, config) == [10.0, 20.0]


def test_smoothing_skips_missing_values():
    x = np.arange(6.0)
    y = np.array([1.0, np.nan, 3.0, np.nan, 5.0, 7.0])
    xs, ys = plot_training.smooth(x, y, 2)
    assert np.array_equal(xs, [0, 2, 4, 5]) and np.all(np.isfinite(ys))
    assert np.allclose(plot_training.smooth(x, y, 1)[1], [1, 3, 5, 7])
    xs, ys = plot_training.smooth(np.arange(3.0), np.array([0.0, 10.0, 0.0]), 3, np.array([1.0, 8.0, 1.0]))
    assert ys[1] == pytest.approx(8.0)  # weighted by episodes: (0 + 80 + 0) / 10


def test_training_plot_refuses_a_folder_without_log(tmp_path):
    with pytest.raises(FileNotFoundError, match="progress.csv"):
        plot_training.main([str(tmp_path), "--out", str(tmp_path / "x.png")])


def test_ablation_chart(tmp_path):
    table = tmp_path / "ablation.csv"
    table.write_text("config,transfer_efficiency,align_success,grasp_success,rmse_cup_acc\n"
                     "full_curriculum,0.92,0.95,1.0,1.2\nfull,0.80,0.90,0.98,2.5\nstages_123,0.10,,0.97,0.8\n")
    assert plot_ablation.main([str(table), "--out", str(tmp_path / "abl.png")]) == 0
    assert (tmp_path / "abl.png").stat().st_size > 10_000 and (tmp_path / "abl.svg").is_file()
    names, cols = plot_ablation.read_table(table)
    assert names == ["full_curriculum", "full", "stages_123"] and math.isnan(cols["align_success"][2])
    bad = tmp_path / "bad.csv"
    bad.write_text("config,transfer_efficiency\nx,0.5\n")
    with pytest.raises(ValueError, match="lacks the columns"):
        plot_ablation.read_table(bad)


def test_ablation_curves_find_the_sweep_runs(tmp_path, capsys):
    sweep = tmp_path / "sweep"
    write_run(sweep / "full" / "seed_1", seed=1)
    write_run(sweep / "full_curriculum" / "seed_0")
    write_run(sweep / "full_curriculum" / "seed_1", seed=2)
    (sweep / "goal_only" / "seed_0").mkdir(parents=True)  # started, no log yet: left out
    runs = plot_ablation_curves.sweep_runs(sweep)
    assert list(runs) == ["full_curriculum", "full"]  # in the paper's order
    assert [r.name for r in runs["full_curriculum"]] == ["seed_0", "seed_1"]
    assert plot_ablation_curves.main([str(sweep), "--out", str(tmp_path / "c.png")]) == 0
    assert (tmp_path / "c.png").stat().st_size > 10_000 and (tmp_path / "c.svg").is_file()
    with pytest.raises(SystemExit) as e:
        plot_ablation_curves.main([str(tmp_path / "none"), "--out", str(tmp_path / "n.png")])
    assert e.value.code == 2 and "no run folder" in capsys.readouterr().err
