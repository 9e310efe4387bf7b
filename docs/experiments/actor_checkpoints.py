"""Is the trained actor better than its own prior, and how steady was it while it trained?

    python docs/experiments/actor_checkpoints.py RUN_DIR [NUM_WINDOWS]

On the same held-out windows as `score.py` (the first NUM_WINDOWS=96 test windows, K=5, T=20), rolls the
run's model out in closed loop at every checkpoint left in RUN_DIR/checkpoints (their step within the phase
they were saved in; `checkpoint_every` and `keep_checkpoints` decide how many are left), with its final
weights, and with the final weights but the actor's learnt change zeroed: the autoregressive prior alone
(`actor_autoregression`), iterated in closed loop. Prints one line each: closed-loop PSNR (dB) and action
MSE. One thread, float32.
"""

import copy
import sys
from pathlib import Path

import torch

from acvg_rl.data.dataset import iter_windows
from acvg_rl.evaluation.loading import load_run_model
from acvg_rl.evaluation.metrics import psnr
from acvg_rl.training.checkpoint import load_checkpoint_file
from score import run_dataset  # docs/experiments/score.py, beside this script

torch.set_num_threads(1)
torch.set_flush_denormal(True)
K, T = 5, 20


def closed_loop(model, windows) -> tuple[float, float]:
    """(mean PSNR over windows and the T frames, mean squared action error) of the closed loop."""
    p, e = [], []
    with torch.no_grad():
        for w in windows:
            ctx, fut = w[:, :K].select("frame", "flow", "action"), w[:, K:]
            pred = model.rollout(ctx, T, "closed_loop")
            p.append(psnr(pred["frame"], fut["frame"]).mean(1))
            e.append((pred["action"] - fut["action"]).pow(2).mean((1, 2)))
    return torch.cat(p).mean().item(), torch.cat(e).mean().item()


def main(run: str, num_windows: int = 96) -> None:
    model, _ = load_run_model(run)
    if not model.has_actor:
        raise SystemExit(f"{run}: this model has no actor")
    windows = list(iter_windows(run_dataset(run), "test", window=K + T, batch_size=16, max_windows=num_windows))
    final = copy.deepcopy(model.state_dict())
    for path in sorted((Path(run) / "checkpoints").glob("ckpt_*.pt")):
        state = load_checkpoint_file(path)  # the trainer's own check: its .sha256, weights_only
        model.load_state_dict(state["model"])
        print(f"{path.name} ({state['phase']}, step {state['step']}): PSNR %.3f dB, action MSE %.4f"
              % closed_loop(model, windows), flush=True)
    model.load_state_dict(final)
    print("final: PSNR %.3f dB, action MSE %.4f" % closed_loop(model, windows), flush=True)
    with torch.no_grad():
        head = model.actor.mlp[-1]
        head.weight.zero_()
        head.bias.zero_()
    print("final, the actor's change zeroed (its prior alone): PSNR %.3f dB, action MSE %.4f"
          % closed_loop(model, windows))


if __name__ == "__main__":
    main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) > 2 else 96)
