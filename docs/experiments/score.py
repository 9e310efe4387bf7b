"""Score one trained run for docs/experiments.md: closed loop / held / true future actions, copy-last, and health.

    python docs/experiments/score.py RUN_DIR [NUM_WINDOWS]

Same held-out windows for every run (the first NUM_WINDOWS=64 test windows, K=5, T=20), one thread, float32.
Prints one JSON line and writes RUN_DIR/exp.json: PSNR / SSIM means (and PSNR at t=20) for each action mode,
the oracle gap (true minus held, with a 95% interval over windows), the actor's gain (closed minus held),
the action MSE of the actor and of holding a_(K-1), the frame change from +1 vs -1 future actions
(`action_effect`) and the share of exactly-zero motion-encoder outputs (`motion_zeros`).
"""

import json
import sys
from pathlib import Path

import torch
from omegaconf import OmegaConf

from acvg_rl.data.dataset import iter_windows
from acvg_rl.evaluation.health import network_health
from acvg_rl.evaluation.loading import load_run_model
from acvg_rl.evaluation.metrics import psnr, ssim
from acvg_rl.world_model import build_world_model

torch.set_num_threads(1)
torch.set_flush_denormal(True)
K, T = 5, 20


def run_dataset(run: str) -> str:
    """The built dataset a run trained on (its config.yaml's data.dataset_dir)."""
    return str(OmegaConf.load(Path(run) / "config.yaml").data.dataset_dir)


def main(run: str, num_windows: int = 64) -> dict:
    torch.manual_seed(0)
    model, record = load_run_model(run)
    dataset = run_dataset(run)
    copy = build_world_model("copy_last", record["image_size"], record["action_dim"])
    scores = {m: {"psnr": [], "ssim": []} for m in ("closed", "held", "true", "copy")}
    action_se = {"closed": [], "held": []}
    health = []
    with torch.no_grad():
        for w in iter_windows(dataset, "test", window=K + T, batch_size=16, max_windows=num_windows):
            ctx, fut = w[:, :K].select("frame", "flow", "action"), w[:, K:]
            preds = {"closed": model.rollout(ctx, T, "closed_loop"), "held": model.rollout(ctx, T, "fixed"),
                     "true": model.rollout(ctx, T, "given", future_actions=fut["action"]),
                     "copy": copy.rollout(ctx, T, "fixed")}
            for m, p in preds.items():
                scores[m]["psnr"].append(psnr(p["frame"], fut["frame"]))
                scores[m]["ssim"].append(ssim(p["frame"], fut["frame"]))
            for m in action_se:
                action_se[m].append((preds[m]["action"] - fut["action"]).pow(2).mean(-1))
            health.append(network_health(model, ctx, T))
    out: dict = {}
    per = {m: {k: torch.cat(v) for k, v in s.items()} for m, s in scores.items()}
    for m, s in per.items():
        out[m] = {"psnr": s["psnr"].mean().item(), "psnr_t20": s["psnr"][:, -1].mean().item(),
                  "ssim": s["ssim"].mean().item()}
    gap = (per["true"]["psnr"] - per["held"]["psnr"]).mean(1)
    out["oracle_gap"] = gap.mean().item()
    out["oracle_gap_ci"] = 1.96 * gap.std().item() / len(gap) ** 0.5
    out["actor_gain"] = (per["closed"]["psnr"] - per["held"]["psnr"]).mean().item()
    out["vs_copy"] = out["closed"]["psnr"] - out["copy"]["psnr"]
    out["min_frame_vs_copy"] = (per["closed"]["psnr"].mean(0) - per["copy"]["psnr"].mean(0)).min().item()
    for m, v in action_se.items():
        out[f"action_mse_{m}"] = torch.cat(v).mean().item()
    out["action_effect"] = sum(h["action_effect"] for h in health) / len(health)
    key = "motion_velocity_encoder/zero_fraction"
    out["motion_zeros"] = sum(h.get(key, 0.0) for h in health) / len(health)
    return out


if __name__ == "__main__":
    result = main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 64)
    print(json.dumps(result))
    with open(f"{sys.argv[1]}/exp.json", "w") as f:
        json.dump(result, f, indent=1)
