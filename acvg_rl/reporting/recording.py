"""A rerun recording (`rerun run.rrd`) of predicted and true clips and of the actions over time."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import rerun as rr
import torch

from acvg_rl.data.transforms import float_to_frames


def _image(frame: torch.Tensor) -> np.ndarray:
    return float_to_frames(frame).permute(1, 2, 0).numpy()


def write_recording(path: str | Path, examples: list[dict[str, torch.Tensor]], model_names: list[str],
                    application_id: str = "acvg_rl") -> Path:
    """Write one .rrd: for each example clip, the context and true future under clip_i/truth, each model's
    prediction under clip_i/<model>, and true and predicted actions as scalar series, on a "frame" timeline."""
    path = Path(path)
    rec = rr.RecordingStream(application_id)
    rec.save(str(path))
    for i, ex in enumerate(examples):
        context, truth, actions = ex["context"], ex["truth"], ex["action"]
        k = context.shape[0]
        for t in range(k + truth.shape[0]):
            rec.set_time("frame", sequence=t)
            rec.log(f"clip_{i}/truth", rr.Image(_image(context[t] if t < k else truth[t - k])))
            for d in range(actions.shape[-1]):
                rec.log(f"clip_{i}/action_{d}/true", rr.Scalars(float(actions[t, d])))
            if t >= k:
                for name in model_names:
                    if name in ex:
                        rec.log(f"clip_{i}/{name}", rr.Image(_image(ex[name][t - k])))
                    if f"{name}_action" in ex:
                        for d in range(actions.shape[-1]):
                            rec.log(f"clip_{i}/action_{d}/{name}", rr.Scalars(float(ex[f"{name}_action"][t - k, d])))
    rec.flush()
    rec.disconnect()
    return path
