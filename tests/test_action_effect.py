"""Does the generator read its actions? Behaviour on a small synthetic scene where the answer is known.

A camera pans over a random texture; the action sets the direction and speed of the pan (a_0 = +1 moves the
view 2 pixels right per frame, -1 left), and actions switch at random inside a window, so the held action
is often wrong. A tiny ACVG-fa is trained for a few hundred steps with the cpu preset's generator options
and training rule (read from configs/preset/cpu.yaml). Then, from one context, rolled out with the pan to the
right and to the left, its predictions must move right and left: the measured image shift follows the sign
of the action, and the two predictions differ far more than noise.

A second scene is a camera driving toward a random scene at forward speed a_0 in {0, 1}: driving on, the
view expands by 1.15 a frame; stopped, it stays. From one context, rolled out fast and stopped, the predicted
frames must expand (the best-fitting magnification > 1.05) and stay (within 0.05 of 1).
"""

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from acvg_rl.data.transforms import flow_maps
from acvg_rl.evaluation.health import network_health
from acvg_rl.world_model import build_world_model
from acvg_rl.training.trainer import Trainer, TrainerConfig

PRESET = OmegaConf.load(Path(__file__).resolve().parents[1] / "configs" / "preset" / "cpu.yaml")
SIZE, K, T, SPEED = 16, 3, 3, 2
WIDTHS = (8, 8, 16)


def _pan_windows(gen: torch.Generator, batch: int, length: int, actions: torch.Tensor | None = None) -> TensorDict:
    """[batch, length] windows of a 16x16 view panning over a 16 x 160 smooth random texture."""
    texture = torch.rand(batch, 3, SIZE, 160, generator=gen)
    texture = torch.nn.functional.avg_pool2d(texture, 3, 1, 1) * 2 - 1  # smooth a little: shifts are measurable
    if actions is None:
        sign = torch.where(torch.rand(batch, 1, generator=gen) < 0.5, -1.0, 1.0)
        flips = torch.rand(batch, length, generator=gen) < 0.3  # the pan reverses at random
        direction = sign * torch.cumprod(torch.where(flips, -1.0, 1.0), dim=1)
        actions = torch.stack([direction, torch.zeros_like(direction)], dim=-1)
    pos = 64 + torch.cat([torch.zeros(batch, 1), torch.cumsum(SPEED * actions[:, :-1, 0], 1)], 1).long()
    frames = torch.stack([torch.stack([texture[b, :, :, p:p + SIZE] for p in pos[b]]) for b in range(batch)])
    return TensorDict(frame=frames, flow=flow_maps(frames), action=actions, batch_size=[batch, length])


def _shift(pred: torch.Tensor, ref: torch.Tensor, max_shift: int = 4) -> torch.Tensor:
    """Per sample, the horizontal shift s (pixels) with pred[..., x] ~ ref[..., x + s] (best L1 on the overlap)."""
    errs = []
    for s in range(-max_shift, max_shift + 1):
        a = pred[..., max_shift:SIZE - max_shift]
        b = ref[..., max_shift + s:SIZE - max_shift + s]
        errs.append((a - b).abs().flatten(1).mean(1))
    return torch.stack(errs, 1).argmin(1) - max_shift


def _train_on(windows, checkpoint_dir) -> torch.nn.Module:
    """A tiny ACVG-fa with the cpu preset's generator options and training rule (configs/preset/cpu.yaml),
    trained 300 generator steps on `windows(gen, batch, length)`; returned in eval mode."""
    torch.manual_seed(0)
    kwargs = {k: v for k, v in OmegaConf.to_container(PRESET.model.kwargs).items() if not k.startswith("actor")}
    kwargs.update(widths=WIDTHS, convlstm_channels=16)
    model = build_world_model("acvg_fa", SIZE, 2, **kwargs)
    gen = torch.Generator().manual_seed(0)
    config = TrainerConfig(phases=["generator"], steps={"generator": 300}, context=K, lr=2e-3, progress=False,
                           adversarial=False, checkpoint_every=10**6, log_every=10**6,
                           teacher_forcing=OmegaConf.to_container(PRESET).get("teacher_forcing", 0.0),
                           loss_reduction=PRESET.loss.get("reduction", "sum"),
                           grad_clip=PRESET.optim.get("grad_clip"), lr_schedule=PRESET.optim.get("schedule", "constant"),
                           warmup_steps=int(PRESET.optim.get("warmup_steps", 0)))
    Trainer(model, None, lambda: windows(gen, 8, K + T), config, checkpoint_dir).run()
    return model.eval()


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    return _train_on(_pan_windows, tmp_path_factory.mktemp("ckpt"))


def test_predictions_move_with_the_action(trained):
    gen = torch.Generator().manual_seed(123)
    right = torch.tensor([1.0, 0.0]).expand(16, K + T, 2).clone()
    window = _pan_windows(gen, 16, K + T, actions=right)
    context = window[:, :K]
    with torch.no_grad():
        go_right = trained.rollout(context, T, "given", future_actions=right[:, K:])["frame"]
        go_left = trained.rollout(context, T, "given", future_actions=-right[:, K:])["frame"]
    # x~_K comes from the context (its a_{K-1} = +1); the first given action, a_K, drives x~_K -> x~_{K+1}.
    torch.testing.assert_close(go_right[:, 0], go_left[:, 0])
    # right pans show what was 2 px to the right of x~_K, left pans what was 2 px to the left
    assert (_shift(go_right[:, 1], go_right[:, 0]) > 0).float().mean() >= 0.9
    assert (_shift(go_left[:, 1], go_left[:, 0]) < 0).float().mean() >= 0.9
    # the two futures differ by far more than the prediction error of the right one
    differ = (go_right[:, 1:] - go_left[:, 1:]).abs().mean()
    error = (go_right[:, 1:] - window[:, K + 1:]["frame"]).abs().mean()
    assert differ > 2 * error


def test_motion_path_is_alive_after_training(trained):
    gen = torch.Generator().manual_seed(7)
    context = _pan_windows(gen, 8, K + T)[:, :K]
    health = network_health(trained, context, T)
    assert health["motion_velocity_encoder/dead_channels"] < 0.5
    assert health["motion_velocity_encoder/zero_fraction"] < 0.6
    assert health["action_effect"] > 0.05


# -- fast vs stop: a camera driving into a scene sees it expand ----------------------------------------------
ZOOM = 1.15  # image scale per frame at full forward speed (a_0 = 1); a_0 = 0 stands still


def _zoom(images: torch.Tensor, scale: torch.Tensor) -> torch.Tensor:
    """images [N, C, H, W] magnified by scale [N] about the centre (bilinear, border padding)."""
    theta = torch.zeros(len(images), 2, 3)
    theta[:, 0, 0] = theta[:, 1, 1] = 1 / scale
    grid = torch.nn.functional.affine_grid(theta, list(images.shape), align_corners=False)
    return torch.nn.functional.grid_sample(images, grid, padding_mode="border", align_corners=False)


def _drive_windows(gen: torch.Generator, batch: int, length: int, actions: torch.Tensor | None = None) -> TensorDict:
    """[batch, length] windows of a camera driving toward a smooth random scene at forward speed a_0 in {0, 1}
    (switching at random, so the held action is often wrong): the view expands by ZOOM ** a_0 per frame."""
    scene = torch.nn.functional.avg_pool2d(torch.rand(batch, 3, 2 * SIZE, 2 * SIZE, generator=gen), 3, 1, 1) * 2 - 1
    if actions is None:
        start = (torch.rand(batch, 1, generator=gen) < 0.5).float()
        flips = torch.rand(batch, length, generator=gen) < 0.3
        speed = (start + torch.cumsum(flips.float(), 1)) % 2
        actions = torch.stack([speed, torch.zeros_like(speed)], dim=-1)
    scale = ZOOM ** torch.cat([torch.zeros(batch, 1), torch.cumsum(actions[:, :-1, 0], 1)], 1)  # [B, L]
    frames = torch.stack([torch.nn.functional.interpolate(_zoom(scene, scale[:, t]), size=(SIZE, SIZE), mode="area")
                          for t in range(length)], dim=1)
    return TensorDict(frame=frames, flow=flow_maps(frames), action=actions, batch_size=[batch, length])


def _scale(pred: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Per sample, the magnification s in 0.8..1.4 with pred ~ zoom(ref, s) (best L1 inside the border)."""
    scales = torch.linspace(0.8, 1.4, 25)
    inner = (slice(None), slice(None), slice(3, SIZE - 3), slice(3, SIZE - 3))
    errs = [(pred - _zoom(ref, torch.full((len(ref),), float(s))))[inner].abs().flatten(1).mean(1) for s in scales]
    return scales[torch.stack(errs, 1).argmin(1)]


@pytest.fixture(scope="module")
def trained_driving(tmp_path_factory):
    return _train_on(_drive_windows, tmp_path_factory.mktemp("ckpt"))


def test_predictions_expand_when_driving_and_hold_still_when_stopped(trained_driving):
    gen = torch.Generator().manual_seed(321)
    moving = torch.tensor([1.0, 0.0]).expand(16, K + T, 2).clone()
    context = _drive_windows(gen, 16, K + T, actions=moving)[:, :K]
    with torch.no_grad():
        fast = trained_driving.rollout(context, T, "given", future_actions=moving[:, K:])["frame"]
        stop = trained_driving.rollout(context, T, "given", future_actions=0 * moving[:, K:])["frame"]
    torch.testing.assert_close(fast[:, 0], stop[:, 0])  # x~_K comes from the context alone
    grow_fast, grow_stop = _scale(fast[:, 1], fast[:, 0]), _scale(stop[:, 1], stop[:, 0])
    assert (grow_fast > 1.05).float().mean() >= 0.9  # driving on: the view expands (ZOOM = 1.15 a frame)
    assert ((grow_stop - 1).abs() <= 0.05).float().mean() >= 0.9  # stopped: it stays
