"""Smoke runs of the trainer (two iterations at two envs): the run folder, the curriculum switch, resume
with the optimiser's and normalisation's state, refusal of damaged checkpoints and policy files, the
behaviour-cloning warm start, and evaluation of the exported policy."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
import torch

from train import bc, policy_io, ppo
from train.presets import preset

pytestmark = pytest.mark.slow  # (make test-fast leaves these out)

ARGS = ["--preset", "smoke", "--no-progress", "--no-plot", "--episode-seconds", "1.0"]


def rows(run):
    with open(run / "progress.csv") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def run1(tmp_path_factory):
    """One iteration of the smoke preset (checkpoint every iteration), 15-step episodes (one ends per env)."""
    run = tmp_path_factory.mktemp("ppo") / "run"
    assert ppo.main(ARGS + ["--run-dir", str(run), "--iterations", "1", "--video-every", "1",
                            "--episode-seconds", "0.25"]) == 0
    return run


def test_run_folder(run1):
    cfg = json.loads((run1 / "config.json").read_text())
    assert cfg["preset"] == "smoke" and cfg["task"]["liquid"] == "proxy"
    assert [s["until_iteration"] for s in cfg["curriculum"]] == list(preset("smoke").stage_until)
    r = rows(run1)
    assert len(r) == 1 and r[0]["iteration"] == "1" and int(r[0]["timesteps"]) == 2 * 16
    assert set(ppo.csv_columns()) == set(r[0])
    assert float(r[0]["kl"]) >= 0 and float(r[0]["lr"]) == pytest.approx(5e-4)
    for flag in ("blown", "fallen", "left"):  # the episode-end rates of the iteration
        assert 0.0 <= float(r[0][flag]) <= 1.0
    assert cfg["args"]["random_start"] is True  # pure PPO: decorrelated first episodes
    prov = cfg["provenance"]  # what the run was made with
    assert prov["backend"] == "taichi-cpu" and prov["torch_device"] in ("cpu", "cuda")
    assert prov["versions"]["torch"] and prov["versions"]["stable-baselines3"] and prov["versions"]["taichi"]
    assert prov["commit"] is None or len(prov["commit"].split("+")[0]) == 40
    assert any((run1 / "tb").iterdir())
    assert list((run1 / "videos" / "iter_000001").glob("*.mp4"))  # --video-every
    d = torch.load(run1 / "policy.pt", weights_only=True)  # loads without unpickling
    assert d["format"] == policy_io.FORMAT
    pol = policy_io.load_policy(run1)
    a = pol(np.zeros((3, pol.obs_dim)))
    assert a.shape == (3, 23) and np.all(np.abs(a) <= 1)
    best = policy_io.load_policy(run1 / "policy_best.pt")  # the one checkpoint is the best so far
    assert best.meta["best"]["iteration"] == 1 and best.meta["best"]["episodes"] == int(r[0]["episodes"]) >= 2
    assert best.meta["best"]["score"][1] == pytest.approx(float(r[0]["episode_return"]), abs=1e-3)
    # each policy file records the training wall up to its iteration, as the log does
    assert best.meta["wall_s"] == pytest.approx(float(r[0]["wall_s"]), abs=0.2)
    assert pol.meta["wall_s"] >= best.meta["wall_s"]


def test_fluid_particles_pick_the_coarsest_lattice_that_holds_them():
    from dexpour_ti.physics import scene

    a = ppo.parse_args(["--liquid", "fluid", "--fluid-particles", "32", "--fill", "0.7"])
    cfg = ppo.build_task_config(a, ppo.resolve_preset(a))
    mug = scene.MugGeometry()
    assert scene.fill_count(mug, 0.7, cfg.particle_spacing) >= 32
    assert cfg.particle_spacing > 0.02  # far coarser than the 1 cm evaluation liquid
    assert ppo.build_task_config(ppo.parse_args([]), ppo.resolve_preset(a)).particle_spacing == 0.01
    with pytest.raises(SystemExit):
        ppo.parse_args(["--fluid-particles", "32"])  # proxies have no lattice


def test_training_draws_the_fill_from_the_evaluated_range_unless_one_is_given():
    """One policy for every fill: by default each reset draws the fill from 0.3-0.7 (the paper's 30 / 50
    / 70 %); --fill trains at one; --fluid-particles sizes the lattice for the lowest fill trained."""
    from dexpour_ti.physics import scene

    a = ppo.parse_args([])
    cfg = ppo.build_task_config(a, ppo.resolve_preset(a))
    assert cfg.fill_range == (0.3, 0.7) and cfg.fills == (0.3, 0.7)
    one = ppo.build_task_config(ppo.parse_args(["--fill", "0.5"]), ppo.resolve_preset(a))
    assert one.fill_range is None and one.fills == (0.5, 0.5)
    fl = ppo.build_task_config(ppo.parse_args(["--liquid", "fluid", "--fluid-particles", "32"]), ppo.resolve_preset(a))
    assert scene.fill_count(scene.MugGeometry(), 0.3, fl.particle_spacing) >= 32
    for bad in ("0.7,0.3", "0.3", "0.3,1.2"):
        with pytest.raises(SystemExit):
            ppo.parse_args(["--fill-range", bad])


def test_best_score_ranks_transfer_then_return():
    eps = lambda tr, ret: [{"transfer_efficiency": tr, "episode_return": ret}] * 2  # noqa: E731
    assert ppo.best_score([]) is None
    assert ppo.best_score(eps(0.9, -5.0)) > ppo.best_score(eps(0.8, 900.0))  # transfer first
    assert ppo.best_score(eps(0.0, 20.0)) > ppo.best_score(eps(0.0, 10.0))  # return breaks ties
    assert ppo.best_score(eps(float("nan"), 3.0)) == (0.0, 3.0)  # no finite transfer counts as none


def test_resume_continues_iterations_optimiser_and_normalisation(run1, tmp_path):
    import shutil

    from dexpour_ti.task.env import DexPourVecEnv

    run = tmp_path / "run"
    shutil.copytree(run1, run)
    ck1 = ppo.latest_checkpoint(run)
    env = DexPourVecEnv(ppo.build_task_config(ppo.parse_args(ARGS), preset("smoke")))
    m1, v1, s1, st1 = ppo.load_checkpoint(ck1, env, preset("smoke"))
    adam1 = next(iter(m1.policy.optimizer.state.values()))["step"].item()
    assert st1["iteration"] == 1 and adam1 == 5 * 4  # 5 epochs x 4 minibatches
    assert ppo.main(["--resume", str(run), "--iterations", "2", "--no-progress", "--no-plot"]) == 0
    r = rows(run)
    assert [x["iteration"] for x in r] == ["1", "2"] and int(r[1]["timesteps"]) == 64
    assert r[1]["stage"] == "2"  # smoke curriculum: stage 2 from iteration 1
    with open(run / "curriculum.csv") as f:  # every switch, with its reason
        assert list(csv.DictReader(f)) == [{"iteration": "1", "timesteps": "32", "from_stage": "1", "to_stage": "2",
                                            "reason": "iteration 1 reached the stage's end 1"}]
    m2, v2, s2, st2 = ppo.load_checkpoint(ppo.latest_checkpoint(run), env, preset("smoke"))
    adam2 = next(iter(m2.policy.optimizer.state.values()))["step"].item()
    assert st2["iteration"] == 2 and adam2 == 2 * adam1  # the optimiser went on, it did not restart
    assert v2.obs_rms.count > v1.obs_rms.count  # normalisation statistics carried over and updated
    from train.adaptive_lr import adapt_lr

    assert s1.lr == pytest.approx(adapt_lr(float(r[0]["lr"]), float(r[0]["kl"])))  # the schedule's state resumed
    assert s2.lr == pytest.approx(adapt_lr(float(r[1]["lr"]), float(r[1]["kl"])))
    scores = [(round(float(x["transfer_efficiency"]), 3), round(float(x["episode_return"]), 3)) for x in r]
    assert st2["best"]["iteration"] == 1 + max(range(len(scores)), key=scores.__getitem__)  # best carried over


def test_damaged_checkpoint_and_policy_are_refused(run1, tmp_path):
    import shutil

    from dexpour_ti.task.env import DexPourVecEnv

    run = tmp_path / "run"
    shutil.copytree(run1, run)
    ck = ppo.latest_checkpoint(run)
    (ck / "model.zip").write_bytes(b"not a zip at all")
    env = DexPourVecEnv(ppo.build_task_config(ppo.parse_args(ARGS), preset("smoke")))
    with pytest.raises(ppo.CheckpointError, match="model.zip is damaged"):
        ppo.load_checkpoint(ck, env, preset("smoke"))
    (ck / "state.json").unlink()
    with pytest.raises(ppo.CheckpointError, match="state.json is missing"):
        ppo.load_checkpoint(ck, env, preset("smoke"))
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"\x00garbage")
    with pytest.raises(policy_io.PolicyFileError, match="not a readable"):
        policy_io.load_policy(bad)
    with pytest.raises(policy_io.PolicyFileError, match="not a dexpour-ti policy"):
        torch.save({"hello": torch.zeros(2)}, bad)
        policy_io.load_policy(bad)
    # a pickled object (could run code on load) is refused by weights_only
    torch.save({"format": policy_io.FORMAT, "obj": object()}, bad)
    with pytest.raises(policy_io.PolicyFileError, match="not a readable"):
        policy_io.load_policy(bad)
    # a policy for another observation size does not run on this env
    pol = policy_io.load_policy(run1 / "policy.pt")
    timed = DexPourVecEnv(ppo.build_task_config(ppo.parse_args(ARGS + ["--obs", "bc"]), preset("smoke")))
    with pytest.raises(policy_io.PolicyFileError, match="observations of 104"):
        pol.check_env(timed)


def test_eval_of_the_exported_policy(run1, tmp_path):
    import json

    from train import export
    from train.eval import evaluate

    out = evaluate("expert", "proxy", 0.7, episodes=1, num_envs=1, seed=3, checkpoint=str(run1 / "policy.pt"),
                   episode_seconds=0.5, progress=False)
    assert out["policy"].startswith("checkpoint:") and out["mean_episode_steps"] == 30
    ck = run1 / "checkpoints" / "iter_000001"
    assert export.main([str(ck), "--out", str(tmp_path / "p.pt")]) == 0
    meta = policy_io.load_policy(tmp_path / "p.pt").meta  # a policy exported from a checkpoint: its training wall
    assert meta["iteration"] == 1 and meta["wall_s"] == json.loads((ck / "state.json").read_text())["wall_s"]


def test_normalised_returns_by_hand():
    rew = np.array([1.0, 2.0, 3.0, 4.0])
    done = np.array([False, True, False, True])
    ret, var = bc.normalised_returns(rew, done, gamma=0.5, clip=100.0, eps=0.0)
    run = np.array([1.0, 2.5, 3.0, 5.5])  # VecNormalize's running discounted return
    assert var == pytest.approx(run.var())
    r = rew / np.sqrt(run.var())
    assert ret == pytest.approx([r[0] + 0.5 * r[1], r[1], r[2] + 0.5 * r[3], r[3]])


def test_device_choice():
    """auto is CUDA exactly when torch sees it; CUDA that torch cannot use, or an unknown name, is refused
    (a usage error, exit 2, on every script's command line)."""
    from train import eval as eval_cli
    from train import export
    from train.device import resolve_device

    assert resolve_device("auto") == ("cuda" if torch.cuda.is_available() else "cpu")
    assert resolve_device("cpu") == "cpu"
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="sees no CUDA device"):
            resolve_device("cuda")
    with pytest.raises(ValueError, match="unknown device 'tpu'"):
        resolve_device("tpu")
    for parse in (lambda: ppo.parse_args(["--device", "tpu"]), lambda: eval_cli.main(["--device", "tpu"]),
                  lambda: export.main(["x", "--out", "y", "--device", "tpu"])):
        with pytest.raises(SystemExit) as e:
            parse()
        assert e.value.code == 2


def test_command_line_overrides_of_the_preset():
    p = ppo.resolve_preset(ppo.parse_args(["--preset", "cpu", "--iterations", "7", "--log-std-init", "-0.7"]))
    assert (p.iterations, p.ppo.log_std_init, p.ppo.gamma) == (7, -0.7, preset("cpu").ppo.gamma)
    assert ppo.resolve_preset(ppo.parse_args(["--preset", "cpu"])) == preset("cpu")
    with pytest.raises(SystemExit):  # the grip's own noise needs the synergy mode's grip
        ppo.parse_args(["--grip-log-std-init", "-1"])
    assert ppo.parse_args(["--action-mode", "synergy", "--grip-log-std-init", "-1"]).grip_log_std_init == -1.0


def test_stage_for():
    cur = preset("cpu").curriculum()
    a, b, c = preset("cpu").stage_until
    assert [ppo.stage_for(i, cur) for i in (0, a - 1, a, b - 1, b, 10 * c)] == [0, 0, 1, 1, 2, 2]
    assert ppo.stage_for(7, None) == 0


def test_behaviour_cloning_warm_start(tmp_path):
    """Short noisy expert demos (2.5 s: approach and closing): the clone's actions get close to the
    expert's, the normalisation comes from the demos and stays frozen, DAgger adds the clone's own
    states, the critic is fitted, exploration is narrowed."""
    from dexpour_ti.task.env import DexPourVecEnv
    from dexpour_ti.task.expert import ScriptedExpert

    args = ppo.parse_args(ARGS + ["--demos", "2", "--episode-seconds", "2.5"])
    assert args.obs == "bc"  # by default with demos
    p = preset("smoke")
    env = DexPourVecEnv(ppo.build_task_config(args, p))
    model, vec, _ = ppo.make_model(env, p, seed=0)
    s = bc.BCSettings(demos=2, dagger_rounds=1, epochs=60, critic_epochs=5)
    data = bc.record(env, ScriptedExpert(env), 2, noise=s.noise, seed=5)  # what warm_start will record first
    assert len(data.obs) == 2 * 150 and data.done.sum() == 2
    m, v = bc.demo_statistics(data.obs)
    norm = np.clip((data.obs - m) / np.sqrt(v + 1e-8), -10, 10)

    def mse():
        with torch.no_grad():
            x = torch.as_tensor(norm, dtype=torch.float32)
            a = model.policy.action_net(model.policy.mlp_extractor.forward_actor(x))
        return float(((a.numpy() - data.act) ** 2).mean())

    before = mse()
    summary = bc.warm_start(model, vec, env, s, seed=5, log=lambda m: None)
    assert mse() < 0.25 * before
    assert summary["rounds"][0]["steps"] > len(data.obs)  # DAgger's episodes were added
    assert vec.obs_rms.mean == pytest.approx(m)
    const = data.obs.astype(np.float64).std(0) < 1e-6
    assert const.any() and np.all(vec.obs_rms.var[const] == 1.0)  # e.g. the bowl height: centred, not scaled
    before_count = vec.obs_rms.count
    vec.obs_rms.update(np.ones((4, data.obs.shape[1])))
    assert vec.obs_rms.count == before_count  # frozen for PPO
    assert np.isfinite(summary["critic_mse"])
    assert torch.allclose(model.policy.log_std, torch.full_like(model.policy.log_std, s.log_std_after))
    assert model.target_kl == s.ppo_target_kl


def test_eval_cli_writes_json_and_video(run1, tmp_path):
    from train import eval as ev

    out = tmp_path / "eval.json"
    assert ev.main(["--checkpoint", str(run1), "--liquid", "proxy", "--episodes", "1", "--num-envs", "1",
                    "--episode-seconds", "0.2", "--json", str(out), "--video", str(tmp_path / "video")]) == 0
    res = json.loads(out.read_text())
    assert res["mean_episode_steps"] == 12 and res["per_episode"]["seed"] == [1000]
    assert res["blown"] == 0.0 and res["per_episode"]["left"] == [0.0]  # the health check's verdict, per episode
    assert list((tmp_path / "video").glob("*.mp4")) and len(list((tmp_path / "video").glob("frame_*.png"))) >= 3


def test_a_run_folder_is_not_overwritten_by_accident(run1, tmp_path):
    import shutil

    run = tmp_path / "run"
    shutil.copytree(run1, run)
    with pytest.raises(ppo.CheckpointError, match="already holds a run"):
        ppo.main(ARGS + ["--run-dir", str(run), "--iterations", "1"])


def test_ppo_with_demos_end_to_end(tmp_path):
    """`--demos`: the clone and its summary are saved, a checkpoint at iteration 0 lets --resume skip the
    cloning, and PPO starts at the fine-tuning learning rate."""
    run = tmp_path / "bc"
    assert ppo.main(ARGS + ["--run-dir", str(run), "--iterations", "1", "--demos", "2", "--dagger-rounds", "0",
                            "--episode-seconds", "0.5"]) == 0
    assert (run / "policy_bc.pt").is_file() and json.loads((run / "bc.json").read_text())["steps"] == 2 * 30
    assert (run / "checkpoints" / "iter_000000").is_dir() and (run / "checkpoints" / "iter_000001").is_dir()
    r = rows(run)
    assert len(r) == 1 and float(r[0]["lr"]) == pytest.approx(bc.BCSettings(demos=1).ppo_lr)
    assert policy_io.load_policy(run / "policy_bc.pt").obs_dim == 81 + 23 + 1


def test_a_failed_video_is_logged_and_training_goes_on(tmp_path, monkeypatch):
    """`--video-every`'s render is a side job: when it fails (no Vulkan driver on a GPU server, say) the
    failure is logged to the console and RUN/videos/failures.log, and render_video returns."""
    import argparse

    from viz import render

    def export(run, model, vec, cfg, name):
        path = run / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"policy")
        return path

    def broken(argv):
        raise RuntimeError("no Vulkan device")

    monkeypatch.setattr(ppo, "export", export)
    monkeypatch.setattr(render, "main", broken)
    said: list[str] = []
    args = argparse.Namespace(liquid="proxy", fill=0.7, backend="taichi-cpu", seed=0)
    ppo.render_video(tmp_path, None, None, None, 3, args, said.append)
    assert "no video (RuntimeError: no Vulkan device); training goes on" in said[0]
    assert "iteration 3: RuntimeError: no Vulkan device" in (tmp_path / "videos" / "failures.log").read_text()
    assert not (tmp_path / "videos" / "policy_iter_000003.pt").exists()  # the temporary policy is gone
