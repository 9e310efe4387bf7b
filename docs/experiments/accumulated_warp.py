"""Is the long-horizon blur the repeated bilinear resampling of the warp decoder? A trained run, rolled out as
trained (each prediction warped again: one bilinear resampling per step) and with the same displacements
and corrections composed onto the last observed frame (one resampling in all, no retraining):

    python docs/experiments/accumulated_warp.py RUN_DIR

D_{t+1}(p) = d_t(p) + D_t(p + d_t(p)), C_{t+1} = warp(C_t, d_t) + r_t, x~_{t+1} = warp(x_{K-1}, D_{t+1}) + C_{t+1}
equals the per-step x~_{t+1} = warp(x~_t, d_t) + r_t but for the interpolation. Prints PSNR (first 96 test
windows, K=5, T=20) held / closed loop / true actions, mean and every third frame. Training with the
composition is the generator option `warp_compose` (docs/experiments.md, "Fifth round").
"""
import sys, torch
import torch.nn.functional as F
from omegaconf import OmegaConf
from pathlib import Path
from acvg_rl.models import blocks
from acvg_rl.data.dataset import iter_windows
from acvg_rl.evaluation.loading import load_run_model
from acvg_rl.evaluation.metrics import psnr
torch.set_num_threads(1); torch.set_flush_denormal(True)
K, T = 5, 20
run = sys.argv[1]
model, _ = load_run_model(run)
dataset = str(OmegaConf.load(Path(run) / "config.yaml").data.dataset_dir)
dec = model.generator.decoder
orig_forward = type(dec).forward
class Acc:
    on = False
    anchor = D = C = None
def forward(self, x, skips, frame, action=None):
    if not Acc.on:
        return orig_forward(self, x, skips, frame, action)
    for up, skip in zip(self.ups, reversed(skips)):
        x = F.interpolate(x, scale_factor=2, mode="bilinear", align_corners=False)
        x = up(x) + skip
    x = self.refine(x)
    out = self._action_head(torch.cat([x, frame], 1), action) if self.action_dim else self.head(torch.cat([x, frame], 1))
    d, r = out[:, :2], out[:, 2:]
    if Acc.anchor is None:
        Acc.anchor, Acc.D, Acc.C = frame, torch.zeros_like(d), torch.zeros_like(r)
    D = d + blocks.warp(Acc.D, d)          # D_{t+1}(p) = d(p) + D_t(p + d(p))
    C = blocks.warp(Acc.C, d) + r          # corrections carried with the motion
    Acc.D, Acc.C = D, C
    return (blocks.warp(Acc.anchor, D) + C).clamp(-1, 1)
type(dec).forward = forward
res = {}
with torch.no_grad():
    for w in iter_windows(dataset, "test", window=K + T, batch_size=16, max_windows=96):
        ctx, fut = w[:, :K].select("frame", "flow", "action"), w[:, K:]
        for acc in (False, True):
            for mode in ("fixed", "closed_loop", "given"):
                Acc.on, Acc.anchor = acc, None
                kw = {"future_actions": fut["action"]} if mode == "given" else {}
                p = model.rollout(ctx, T, mode, **kw)["frame"]
                res.setdefault((acc, mode), []).append(psnr(p, fut["frame"]))
for (acc, mode), v in res.items():
    v = torch.cat(v)
    print("accumulated" if acc else "per-step   ", mode, f"{v.mean():.2f}", "t1..20:", " ".join(f"{x:.1f}" for x in v.mean(0)[::3].tolist()))
