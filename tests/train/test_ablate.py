"""The ablation sweep on a local Ray: a bad configuration is refused before Ray or any folder starts; two
configurations x one seed at a tiny budget make the table files (markdown, CSV with the paper's numbers,
per-run CSV, chart); started again after an interruption, the sweep keeps the finished run and only
evaluates the one that was trained but not evaluated."""

from __future__ import annotations

import csv

import pytest

from train import ablate

TINY = ["--preset", "smoke", "--iterations", "1", "--seeds", "0", "--eval-episodes", "1", "--eval-num-envs", "1",
        "--fill", "0.2", "--episode-seconds", "0.2", "--cpus-per-run", "1"]


def test_bad_configuration_is_refused_before_anything_starts(tmp_path):
    out = tmp_path / "abl"
    with pytest.raises(SystemExit) as e:
        ablate.main([*TINY, "--configs", "full,stages_12", "--out", str(out)])
    assert e.value.code == 2 and not out.exists()
    with pytest.raises(SystemExit):
        ablate.main([*TINY, "--configs", "full", "--seeds", "a,b", "--out", str(out)])
    assert not out.exists()
    with pytest.raises(SystemExit):  # a PBF lattice for proxies
        ablate.main([*TINY, "--configs", "full", "--fluid-particles", "32", "--out", str(out)])
    assert not out.exists()


def test_run_cost_without_summary_comes_from_progress(tmp_path):
    """A run without summary.json (trained before it existed): its time per iteration from progress.csv,
    the first iteration (compiling) left out, the mean and the median (a pause of 50 s in one iteration
    moves the mean, not the median), the wall time from trained.json; with summary.json, summary.json's
    numbers, and its wall time over every leg of a resumed run rather than the last leg's."""
    (tmp_path / "progress.csv").write_text("iteration,iter_s\n1,9.0\n2,1.0\n3,2.0\n4,50.0\n5,1.5\n")
    (tmp_path / "trained.json").write_text('{"wall_s": 60.0}')
    assert ablate.run_cost(tmp_path) == {"mean_iteration_s": 13.625, "median_iteration_s": 1.75, "peak_rss_mb": None,
                                         "particles_per_env": None, "wall_s": 60.0}
    (tmp_path / "summary.json").write_text('{"mean_iteration_s": 1.25, "peak_rss_mb": 600.0, "particles_per_env": 32, '
                                           '"wall_s": 400.0}')
    assert ablate.run_cost(tmp_path) == {"mean_iteration_s": 1.25, "median_iteration_s": 1.75, "peak_rss_mb": 600.0,
                                         "particles_per_env": 32, "wall_s": 400.0}
    # a result written before the median existed, with the last leg's wall, gets the folder's figures
    old = {"config": "full", "seed": 0, "train_wall_s": 60.0, "mean_iteration_s": 1.25, "transfer_efficiency": 0.5}
    assert ablate.with_cost(dict(old), tmp_path) == {**old, "train_wall_s": 400.0, "median_iteration_s": 1.75,
                                                    "peak_rss_mb": 600.0, "particles_per_env": 32}


@pytest.mark.slow
def test_sweep_makes_the_table_and_resumes(tmp_path):
    out = tmp_path / "abl"
    args = [*TINY, "--configs", "goal_only,stages_234", "--out", str(out)]
    assert ablate.main(args) == 0
    with open(out / "table.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["config"] for r in rows] == ["goal_only", "stages_234"]
    assert [r["paper_config"] for r in rows] == ["7", "6"] and rows[0]["seeds"] == "1"
    assert rows[0]["transfer_efficiency"] != "" and rows[0]["paper_transfer_efficiency"] == "0.0"
    assert "| 7 | goal_only | 1 |" in (out / "table.md").read_text() and (out / "table.png").is_file()
    assert (out / "curves.png").is_file()  # the gates' rates while training
    with open(out / "runs.csv") as f:
        runs = list(csv.DictReader(f))
    assert len(runs) == 2
    # what each run cost, from train/ppo.py's summary.json: goal_only has no curriculum (32 proxy spheres
    # throughout), stages_234 stopped in the curriculum's first stage (1 sphere)
    assert all(float(r["peak_rss_mb"]) > 100 for r in runs)
    # one iteration each, the compiling one, which the time per iteration leaves out
    assert all(float(r["train_wall_s"]) > 0 and r["median_iteration_s"] == "" for r in runs)
    assert [r["particles_per_env"] for r in runs] == ["32", "1"]
    assert float(runs[0]["mean_episode_steps"]) == 12  # 0.2 s at 60 Hz
    kept = out / "goal_only" / "seed_0" / "result.json"
    kept_time = kept.stat().st_mtime_ns
    # interrupted after stages_234 trained, before its evaluation finished
    (out / "stages_234" / "seed_0" / "result.json").unlink()
    (out / "stages_234" / "seed_0" / "eval.json").unlink()
    trained_rows = (out / "stages_234" / "seed_0" / "progress.csv").read_text()
    assert ablate.main(args) == 0
    assert kept.stat().st_mtime_ns == kept_time  # the finished run was left alone
    assert (out / "stages_234" / "seed_0" / "result.json").is_file()  # evaluated now
    assert (out / "stages_234" / "seed_0" / "progress.csv").read_text() == trained_rows  # not trained again
