"""The patch discriminator (which frames and pixels each logit sees), feature matching against hand-computed
values, and both in a training run."""

import pytest
import torch
from tensordict import TensorDict

from acvg_rl.method.adversarial_loss import AdversarialLoss
from acvg_rl.models.registry import build_discriminator
from acvg_rl.training.trainer import Trainer
from training_helpers import K, SIZE, T, batch_sampler, tiny_world_model, trainer_config


def _patch(scales=2):
    torch.manual_seed(0)
    return build_discriminator(SIZE, num_frames=K + T, context=K, kind="patch", widths=(4, 8), scales=scales)


def test_patch_logits_per_frame_patch_and_scale():
    # 16x16 frames, two stride-2 stages: 4x4 patches at full resolution, 2x2 at half; T frames each
    logits = _patch()(torch.rand(3, K + T, 3, SIZE, SIZE) * 2 - 1)
    assert logits.shape == (3, T * (4 * 4 + 2 * 2))


def test_patch_logits_see_a_frame_and_its_predecessor_only():
    disc, frames = _patch(scales=1), torch.rand(1, K + T, 3, SIZE, SIZE) * 2 - 1
    base = disc(frames).reshape(T, -1)
    # frames before the last context frame are never judged
    early = frames.clone()
    early[:, :K - 1] = 0
    torch.testing.assert_close(disc(early).reshape(T, -1), base)
    # predicted frame j enters the logits of frame j (itself) and of frame j + 1 (its predecessor) only
    changed = frames.clone()
    changed[:, K + 1] += 0.5
    moved = (disc(changed).reshape(T, -1) - base).abs().amax(-1) > 0
    assert moved.tolist() == [False, True, True]


def test_patch_logits_are_local():
    disc, frames = _patch(scales=1), torch.rand(1, K + T, 3, SIZE, SIZE) * 2 - 1
    base = disc(frames).reshape(T, 4, 4)
    changed = frames.clone()
    changed[:, K, :, 0, 0] += 1.0  # the top-left pixel of the first predicted frame
    diff = (disc(changed).reshape(T, 4, 4) - base).abs()
    assert diff[0, 0, 0] > 0
    assert diff[0, 3, 3] == 0 and diff[0, 2:, 2:].amax() == 0  # a far patch does not see it


def test_bad_discriminator_kind_and_sizes_are_refused():
    with pytest.raises(ValueError, match="kind must be one of"):
        build_discriminator(SIZE, num_frames=K + T, kind="pixel")
    with pytest.raises(ValueError, match="multiple of"):
        build_discriminator(18, num_frames=K + T, context=K, kind="patch", widths=(4, 8), scales=2)
    with pytest.raises(ValueError, match="context"):
        build_discriminator(SIZE, num_frames=K + T, context=K + T, kind="patch")


class _IdentityFeatures(torch.nn.Module):
    """logit 0 per clip; its one 'stage' of features is the clip itself, so feature matching is an L1."""

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.ones(()))

    def forward(self, clip, return_features=False):
        logits = clip.flatten(1).mean(-1) * 0
        return (logits, [self.w * clip]) if return_features else logits


def _window(pred):
    context, future = torch.zeros(2, K, 3, 4, 4), torch.zeros(2, T, 3, 4, 4)
    return TensorDict({"frame": future, "context": {"frame": context}, "pred": {"frame": pred}}, batch_size=[2])


def test_feature_matching_is_the_weighted_l1_between_features():
    pred = torch.full((2, T, 3, 4, 4), 0.5, requires_grad=True)
    disc = _IdentityFeatures()
    out = AdversarialLoss(disc, weight=1e-4, feature_matching=2.0)(_window(pred))
    # features = the K + T clip: the context agrees, the T predicted frames are 0.5 off
    assert out["loss_feature_matching"].item() == pytest.approx(2.0 * 0.5 * T / (K + T))
    out["loss_feature_matching"].backward()
    assert pred.grad is not None and disc.w.grad is None  # it trains the generator, not the discriminator
    assert AdversarialLoss(disc, feature_matching=1.0)(_window(torch.zeros(2, T, 3, 4, 4)))[
        "loss_feature_matching"].item() == 0.0
    assert "loss_feature_matching" not in AdversarialLoss(disc)(_window(pred)).keys()
    with pytest.raises(ValueError, match="feature_matching"):
        AdversarialLoss(disc, feature_matching=-1.0)


@pytest.mark.parametrize("kind", ["window", "patch"])
def test_training_with_feature_matching_moves_the_discriminator(tmp_path, kind):
    kwargs = dict(widths=(4, 4, 4, 4)) if kind == "window" else dict(widths=(4, 8))
    torch.manual_seed(1)
    disc = build_discriminator(SIZE, num_frames=K + T, context=K, kind=kind, **kwargs)
    start = {k: v.clone() for k, v in disc.state_dict().items()}
    trainer = Trainer(tiny_world_model(), disc, batch_sampler(), trainer_config(
        phases=["generator"], steps={"generator": 3}, feature_matching_weight=1.0, adversarial_weight=0.01),
        tmp_path / "run")
    trainer.run()
    assert any(not torch.equal(v, start[k]) for k, v in disc.state_dict().items())
    assert all(row["loss_feature_matching"] > 0 for row in trainer.history)
