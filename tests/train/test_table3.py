"""Table III from two sweep folders: each side's mean and spread over its finished seeds, the paper's
sample efficiency (transfer in percent per sample trained on) from the run's iterations and samples per
iteration, a failed run left out, and a sweep without a finished run refused with its path named."""

from __future__ import annotations

import csv
import json

import pytest

from train import table3


def fake_run(sweep, seed, transfer, iteration_s, *, error=None, config="full_curriculum"):
    run = sweep / config / f"seed_{seed}"
    run.mkdir(parents=True)
    row = {"config": config, "seed": seed, "transfer_efficiency": transfer, "grasp_success": 1.0, "gate_mu": 1.0,
           "gate_v": 0.5, "gate_rho": 0.25, "max_cup_height": 0.4, "iterations": 10, "mean_episode_steps": 300.0,
           "mean_iteration_s": iteration_s, "median_iteration_s": iteration_s, "peak_rss_mb": 700.0,
           "particles_per_env": 32}
    if error:
        row["error"] = error
    (run / "result.json").write_text(json.dumps(row))
    (run / "config.json").write_text(json.dumps({"steps_per_iteration": 1024}))
    rows = "".join(f"{i},1,8,0.5,{transfer},0.1,0.0,0.2,{iteration_s}\n" for i in range(1, 11))
    header = "iteration,stage,episodes,gate_lambda,gate_mu,gate_v,gate_rho,fallen,iter_s\n"
    (run / "progress.csv").write_text(header + rows)


def test_table3_from_two_sweeps(tmp_path, capsys):
    proxy, fluid, out = tmp_path / "proxy", tmp_path / "fluid", tmp_path / "t3"
    fake_run(proxy, 0, 0.5, 2.0)
    fake_run(proxy, 1, 0.3, 2.2)
    fake_run(fluid, 0, 0.4, 6.0)
    fake_run(fluid, 1, 0.9, 9.0, error="training failed")  # left out
    assert table3.main(["--proxy", str(proxy), "--fluid", str(fluid), "--out", str(out)]) == 0
    with open(out / "table3.csv") as f:
        rows = {r["metric"]: r for r in csv.DictReader(f)}
    assert float(rows["transfer_efficiency"]["proxy"]) == pytest.approx(0.4)
    assert float(rows["transfer_efficiency"]["proxy_std"]) == pytest.approx(0.1414, abs=1e-4)
    assert float(rows["transfer_efficiency"]["fluid"]) == pytest.approx(0.4)  # the failed seed is not in it
    assert float(rows["mean_iteration_s"]["fluid"]) == pytest.approx(6.0)
    assert float(rows["samples"]["proxy"]) == 10240
    assert float(rows["sample_efficiency"]["proxy"]) == pytest.approx(100 * 0.4 / 10240)
    assert float(rows["median_iteration_s"]["paper_fluid"]) == 52.2 and rows["mean_iteration_s"]["paper_fluid"] == ""
    md = (out / "table3.md").read_text()
    assert (out / "curves.png").is_file()  # both sides' gate rates while training
    assert "seeds 0,1" in md and "seeds 0)" in md and "| transfer efficiency | 40.0 % ± 14.1 | 92.0 % |" in md


def test_a_sweep_without_finished_runs_is_a_usage_error(tmp_path, capsys):
    proxy = tmp_path / "proxy"
    fake_run(proxy, 0, 0.5, 2.0)
    with pytest.raises(SystemExit) as e:
        table3.main(["--proxy", str(proxy), "--fluid", str(tmp_path / "none"), "--out", str(tmp_path / "t3")])
    assert e.value.code == 2 and str(tmp_path / "none") in capsys.readouterr().err
    assert not (tmp_path / "t3").exists()
