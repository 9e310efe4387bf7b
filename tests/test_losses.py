"""The loss modules against hand-computed values, and the MCNet margin rule."""

import pytest
import torch
from tensordict import TensorDict

from acvg_rl.method.action_loss import ActionLoss
from acvg_rl.method.adversarial_loss import AdversarialLoss, margin_rule
from acvg_rl.method.reconstruction_loss import ReconstructionLoss, gradient_difference


def _td(frame, flow, pred_frame, pred_flow):
    b, t = frame.shape[:2]
    return TensorDict({"frame": frame, "flow": flow, "pred": {"frame": pred_frame, "flow": pred_flow}}, batch_size=[b, t])


def test_gradient_difference_by_hand():
    # One 1-channel 2x2 image: target [[0, 1], [0, 3]], prediction zero.
    target = torch.tensor([[0.0, 1.0], [0.0, 3.0]]).reshape(1, 1, 1, 2, 2)
    pred = torch.zeros_like(target)
    # Along i (rows): |0-0|, |3-1| -> mean over 2 = 1.0; along j (columns): |1-0|, |3-0| -> mean 2.0.
    assert gradient_difference(pred, target).item() == pytest.approx(3.0)
    assert gradient_difference(target, target).item() == 0.0
    # Exponent 2: rows (0 + 4) / 2 = 2, columns (1 + 9) / 2 = 5.
    assert gradient_difference(pred, target, p=2).item() == pytest.approx(7.0)


def test_reconstruction_loss_sums_over_horizon_and_averages_batch():
    frame = torch.zeros(2, 3, 1, 2, 2)
    pred = torch.zeros_like(frame)
    pred[0, :, 0, 0, 0] = 1.0  # in batch item 0, one of 4 pixels off by 1 at every step
    flow = torch.zeros_like(frame)
    losses = ReconstructionLoss()(_td(frame, flow, pred, flow.clone()))
    # per step: item 0 error 1/4, item 1 0 -> mean over batch 1/8; summed over 3 steps: 3/8.
    assert losses["loss_frame"].item() == pytest.approx(3 / 8)
    # gdl per step item 0: rows |0-1| at column 0 -> 1/2, columns 1/2 -> 1; batch mean 1/2, 3 steps -> 1.5.
    assert losses["loss_frame_gdl"].item() == pytest.approx(1.5)
    assert losses["loss_flow"].item() == 0.0 and losses["loss_flow_gdl"].item() == 0.0
    assert set(losses.keys()) == {"loss_frame", "loss_frame_gdl", "loss_flow", "loss_flow_gdl"}


def test_reconstruction_loss_keys_are_configurable():
    loss = ReconstructionLoss()
    loss.set_keys(frame="target_frame")
    x = torch.ones(1, 1, 1, 2, 2)
    td = TensorDict({"target_frame": x, "flow": x, "pred": {"frame": x * 0, "flow": x}}, batch_size=[1, 1])
    assert loss(td)["loss_frame"].item() == pytest.approx(1.0)


def test_action_loss_squared_error_by_hand():
    action = torch.tensor([[[1.0, 0.0], [0.0, 0.0]]])  # [B=1, T=2, m=2]
    pred = torch.tensor([[[0.0, 0.0], [0.5, -0.5]]])
    # ("pred", "action") is what the generator was fed (here the true actions, teacher-forced): not scored
    td = TensorDict({"action": action, "pred": {"action_pred": pred, "action": action}}, batch_size=[1, 2])
    # step 1: 1^2 = 1; step 2: 0.25 + 0.25 = 0.5; summed: 1.5
    assert ActionLoss()(td)["loss_action"].item() == pytest.approx(1.5)
    assert ActionLoss(p=1)(td)["loss_action"].item() == pytest.approx(2.0)
    # mean over batch, steps and dimensions (the official MSE): 1.5 / 4
    assert ActionLoss(reduction="mean")(td)["loss_action"].item() == pytest.approx(0.375)


def test_reconstruction_mean_reduction_divides_the_sum_by_the_horizon():
    torch.manual_seed(0)
    td = TensorDict({"frame": torch.rand(2, 4, 3, 8, 8), "flow": torch.rand(2, 4, 3, 8, 8),
                     "pred": {"frame": torch.rand(2, 4, 3, 8, 8), "flow": torch.rand(2, 4, 3, 8, 8)}},
                    batch_size=[2, 4])
    summed, mean = ReconstructionLoss()(td), ReconstructionLoss(reduction="mean")(td)
    for key in ("loss_frame", "loss_frame_gdl", "loss_flow", "loss_flow_gdl"):
        assert mean[key].item() == pytest.approx(summed[key].item() / 4, rel=1e-5)


@pytest.mark.parametrize(
    "real, fake, expected",
    [
        (0.6, 0.6, (True, True)),    # balanced: both learn
        (0.2, 0.6, (False, True)),   # the discriminator is winning on real: it skips
        (0.6, 0.8, (True, False)),   # the discriminator is losing: the generator's adversarial term skips
        (0.1, 0.9, (True, True)),    # both would skip: both update
    ],
)
def test_margin_rule(real, fake, expected):
    assert margin_rule(real, fake, margin=0.3) == expected


class _ConstantDiscriminator(torch.nn.Module):
    def __init__(self):
        super().__init__()
        self.bias = torch.nn.Parameter(torch.zeros(()))

    def forward(self, clip):
        return clip.flatten(1).mean(-1) * 0 + self.bias


def test_adversarial_loss_values_and_gradient_paths():
    disc = _ConstantDiscriminator()
    context = torch.zeros(2, 2, 3, 4, 4)
    future = torch.zeros(2, 3, 3, 4, 4)
    pred = torch.zeros_like(future, requires_grad=True)
    td = TensorDict({"frame": future, "context": {"frame": context}, "pred": {"frame": pred}}, batch_size=[2])
    out = AdversarialLoss(disc, weight=1e-4)(td)
    ln2 = torch.log(torch.tensor(2.0)).item()
    # logits 0 everywhere: every BCE is ln 2.
    assert out["loss_adversarial"].item() == pytest.approx(1e-4 * ln2)
    assert out["loss_discriminator"].item() == pytest.approx(2 * ln2)
    # the discriminator's loss does not reach the generator's prediction
    out["loss_discriminator"].backward()
    assert pred.grad is None
    assert disc.bias.grad is not None
