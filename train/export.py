"""Write the weights-only policy file (train/policy_io.py) of any checkpoint of a run.

    python train/export.py runs/ppo/bc_ppo/checkpoints/iter_000150 --out policies/bc_ppo_cpu.pt

The run folder's policy.pt is always its latest checkpoint's; this picks another one (e.g. before a
collapse seen in the training curve). The checkpoint's pickles are read, so only export your own runs.
"""

from __future__ import annotations

import json
import pickle
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from dexpour_ti import cli  # noqa: E402
from train.device import DEVICES, device_or_usage_error  # noqa: E402


def export_checkpoint(ck: Path, out: Path, device: str = "cpu") -> Path:
    """The policy of checkpoint folder `ck` (inside RUN/checkpoints/) as a policy file at `out`."""
    from stable_baselines3 import PPO

    from train.runs import CheckpointError, export_to

    run = ck.parent.parent
    for f in (ck / "model.zip", ck / "vecnormalize.pkl", ck / "state.json", run / "config.json"):
        if not f.is_file():
            raise CheckpointError(f"{f} is missing: {ck} is not a checkpoint of a run folder")
    try:
        model = PPO.load(ck / "model.zip", device=device, custom_objects={"learning_rate": 0.0, "lr_schedule": lambda _: 0.0})
        with open(ck / "vecnormalize.pkl", "rb") as f:
            vec = pickle.load(f)
    except Exception as e:  # noqa: BLE001
        raise CheckpointError(f"checkpoint {ck} is damaged ({type(e).__name__}: {str(e)[:200]})") from None
    task = json.loads((run / "config.json").read_text())["task"]
    state = json.loads((ck / "state.json").read_text())
    meta = {"run": str(run), "checkpoint": ck.name, "iteration": state["iteration"], "timesteps": state["timesteps"],
            "wall_s": state.get("wall_s")}  # (the training wall up to that checkpoint, across resumes)
    return export_to(out, model, vec, task, meta)


def main(argv: list[str] | None = None) -> int:
    p = cli.parser(__doc__, backend=False)
    p.add_argument("checkpoint", type=Path, help="RUN/checkpoints/iter_N")
    p.add_argument("--out", type=Path, required=True)
    p.add_argument("--device", default="auto", choices=DEVICES, help="where torch loads the checkpoint")
    a = cli.parse(p, argv)
    device = device_or_usage_error(p, a.device)
    print(f"wrote {export_checkpoint(a.checkpoint, a.out, device)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
