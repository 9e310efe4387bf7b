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


def test_inverse_error_step_weighting_by_hand():
    # One item, two steps, one pixel: errors 0.1 at step 1 and 0.3 at step 2.
    frame = torch.zeros(1, 2, 1, 1, 1)
    pred = torch.tensor([0.1, 0.3]).reshape(1, 2, 1, 1, 1).requires_grad_(True)
    td = _td(frame, frame.clone(), pred, frame.clone())
    loss = ReconstructionLoss(reduction="mean", step_weighting="inverse_error")(td)
    # weights 1/0.1 and 1/0.3 normalized to mean 1: 1.5 and 0.5; mean of 0.15 and 0.15 -> 0.15
    assert loss["loss_frame"].item() == pytest.approx(0.15)
    loss["loss_frame"].backward()
    # the gradient is d/de of mean(log e) up to the scale: each step by 1 / its error (3 : 1 here)
    assert pred.grad.flatten().tolist() == pytest.approx([0.75, 0.25])
    # equal errors: the plain mean
    even = _td(frame, frame.clone(), torch.full_like(frame, 0.2), frame.clone())
    assert ReconstructionLoss(reduction="mean", step_weighting="inverse_error")(even)["loss_frame"].item() \
        == pytest.approx(0.2)
    with pytest.raises(ValueError, match="step_weighting"):
        ReconstructionLoss(step_weighting="log")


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
    assert out["discriminator_loss"].item() == pytest.approx(2 * ln2)
    assert out["discriminator_loss_real"].item() == pytest.approx(ln2)
    assert out["discriminator_loss_fake"].item() == pytest.approx(ln2)
    # the discriminator's entries are not loss_* terms: the natural sum is the generator's adversarial term
    assert [k for k in out.keys() if k.startswith("loss_")] == ["loss_adversarial"]
    # the discriminator's loss does not reach the generator's prediction...
    out["discriminator_loss"].backward()
    assert pred.grad is None
    assert disc.bias.grad is not None
    # ...and the generator's term does not reach the discriminator's weights
    disc.bias.grad = None
    out["loss_adversarial"].backward()
    assert pred.grad is not None and disc.bias.grad is None


class _MeanDiscriminator(torch.nn.Module):
    """A discriminator with a weight that depends on its input: logit = w * mean(clip) + b."""

    def __init__(self):
        super().__init__()
        self.w = torch.nn.Parameter(torch.tensor(0.5))
        self.b = torch.nn.Parameter(torch.tensor(0.1))

    def forward(self, clip):
        return self.w * clip.flatten(1).mean(-1) + self.b


def _objective_setup():
    from acvg_rl.method.objective import ACVGObjective
    from acvg_rl.method.phases import PHASES
    from acvg_rl.world_model import build_world_model

    torch.manual_seed(0)
    wm = build_world_model("acvg", image_size=16, widths=(4, 4, 4), encoder_kernels=(3, 3, 3), convlstm_channels=4,
                           actor_conv_channels=2, actor_mlp_widths=(4,), actor_dropout=0.0)
    frames = torch.rand(2, 5, 3, 16, 16) * 2 - 1
    flow = torch.cat([torch.zeros_like(frames[:, :1]), frames[:, 1:] - frames[:, :-1]], 1)
    window = TensorDict(frame=frames, flow=flow, action=torch.rand(2, 5, 2), batch_size=[2, 5])
    disc = _MeanDiscriminator()
    objective = ACVGObjective(wm, PHASES["dual"], 2, adversarial=AdversarialLoss(disc))
    return wm, disc, window, objective


def test_objective_is_a_torchrl_loss_module_with_settable_keys():
    from torchrl.objectives import LossModule

    wm, _, window, objective = _objective_setup()
    assert isinstance(objective, LossModule)
    assert objective.in_keys == ["frame", "flow", "action"]
    losses = objective(window)
    assert list(losses.keys()) == objective.out_keys == [
        "loss_frame", "loss_frame_gdl", "loss_flow", "loss_flow_gdl", "loss_action", "loss_adversarial",
        "discriminator_loss", "discriminator_loss_real", "discriminator_loss_fake"]
    # The same window under other names, read through set_keys: the same losses, bit for bit.
    renamed = TensorDict({"pixels": window["frame"], ("obs", "flow"): window["flow"], "act": window["action"]},
                         batch_size=window.batch_size)
    objective.set_keys(frame="pixels", flow=("obs", "flow"), action="act")
    assert objective.in_keys == ["pixels", ("obs", "flow"), "act"]
    again = objective(renamed)
    for key in losses.keys():
        torch.testing.assert_close(again[key], losses[key], rtol=0, atol=0)
    with pytest.raises(ValueError, match="not an accepted tensordict key"):
        objective.set_keys(observation="pixels")


def test_objective_natural_sum_trains_the_model_and_discriminator_loss_the_discriminator():
    wm, disc, window, objective = _objective_setup()
    losses = objective(window)
    total = sum(v for k, v in losses.items() if k.startswith("loss_"))
    expected = sum(losses[k] for k in ("loss_frame", "loss_frame_gdl", "loss_flow", "loss_flow_gdl", "loss_action",
                                       "loss_adversarial"))
    assert total.item() == expected.item()
    total.backward(retain_graph=True)
    assert all(p.grad is None for p in disc.parameters())  # no gradient of the model's sum in the discriminator
    assert wm.generator.decoder.head.weight.grad.abs().sum() > 0
    wm.zero_grad(set_to_none=True)
    losses["discriminator_loss"].backward()
    assert all(p.grad is None for p in wm.parameters())  # nor of the discriminator's loss in the model
    assert disc.w.grad is not None and disc.b.grad is not None


def test_input_action_noise_perturbs_what_the_model_reads_and_leaves_the_targets_clean():
    from acvg_rl.method.objective import ACVGObjective
    from acvg_rl.method.phases import PHASES
    from tensordict import TensorDict

    seen = []

    class Recorder(torch.nn.Module):
        has_actor = True

        def forward(self, context, horizon, action_mode, future_actions=None, teacher_mask=None, isolate_actor=False):
            seen.append((context.get("action").clone(), None if future_actions is None else future_actions.clone()))
            b = context.batch_size[0]
            return TensorDict({"frame": torch.zeros(b, horizon, 3, 8, 8), "flow": torch.zeros(b, horizon, 3, 8, 8),
                               "action_pred": torch.zeros(b, horizon, 2)}, [b, horizon])

    window = TensorDict({"frame": torch.zeros(4, 5, 3, 8, 8), "flow": torch.zeros(4, 5, 3, 8, 8),
                         "action": torch.ones(4, 5, 2)}, [4, 5])
    clean = ACVGObjective(Recorder(), PHASES["dual"], 3, teacher_forcing=1.0)
    noisy = ACVGObjective(Recorder(), PHASES["dual"], 3, teacher_forcing=1.0, input_action_noise=0.5)
    clean.predict(window)
    td = noisy.predict(window)
    (ctx_clean, given_clean), (ctx_noisy, given_noisy) = seen
    assert torch.equal(ctx_clean, torch.ones(4, 3, 2)) and torch.equal(given_clean, torch.ones(4, 2, 2))
    assert (ctx_noisy - 1).std() == pytest.approx(0.5, rel=0.5) and not torch.equal(given_noisy, given_clean)
    assert torch.equal(td["action"], torch.ones(4, 2, 2))  # the targets
    assert torch.equal(td["context", "action"], torch.ones(4, 3, 2))
    with pytest.raises(ValueError, match="input_action_noise"):
        ACVGObjective(Recorder(), PHASES["dual"], 3, input_action_noise=-1.0)


def test_input_action_noise_share_draws_the_noisy_windows():
    from acvg_rl.method.objective import ACVGObjective
    from acvg_rl.method.phases import PHASES
    from tensordict import TensorDict

    seen = []

    class Recorder(torch.nn.Module):
        has_actor = True

        def forward(self, context, horizon, action_mode, future_actions=None, teacher_mask=None, isolate_actor=False):
            seen.append(context.get("action").clone())
            b = context.batch_size[0]
            return TensorDict({"frame": torch.zeros(b, horizon, 3, 8, 8), "flow": torch.zeros(b, horizon, 3, 8, 8),
                               "action_pred": torch.zeros(b, horizon, 2)}, [b, horizon])

    window = TensorDict({"frame": torch.zeros(400, 5, 3, 8, 8), "flow": torch.zeros(400, 5, 3, 8, 8),
                         "action": torch.zeros(400, 5, 2)}, [400, 5])
    ACVGObjective(Recorder(), PHASES["generator"], 3, input_action_noise=0.3, input_action_noise_share=0.25).predict(window)
    noisy = (seen[0] != 0).any(-1).any(-1)  # a window is noisy in every action or in none
    assert ((seen[0] != 0).all(-1).all(-1) == noisy).all()
    assert 0.15 < noisy.float().mean() < 0.35
    with pytest.raises(ValueError, match="share"):
        ACVGObjective(Recorder(), PHASES["dual"], 3, input_action_noise_share=1.5)


def test_input_action_noise_on_the_generator_gives_the_actor_the_clean_actions():
    from acvg_rl.method.objective import ACVGObjective
    from acvg_rl.method.phases import PHASES
    from tensordict import TensorDict

    seen = []

    class Recorder(torch.nn.Module):
        has_actor = True

        def forward(self, context, horizon, action_mode, future_actions=None, teacher_mask=None, isolate_actor=False,
                    actor_actions=None):
            seen.append((context.get("action").clone(), future_actions.clone(), actor_actions))
            b = context.batch_size[0]
            return TensorDict({"frame": torch.zeros(b, horizon, 3, 8, 8), "flow": torch.zeros(b, horizon, 3, 8, 8),
                               "action_pred": torch.zeros(b, horizon, 2)}, [b, horizon])

    window = TensorDict({"frame": torch.zeros(4, 5, 3, 8, 8), "flow": torch.zeros(4, 5, 3, 8, 8),
                         "action": torch.arange(40.0).reshape(4, 5, 2)}, [4, 5])
    for on in ("model", "generator"):
        ACVGObjective(Recorder(), PHASES["dual"], 3, teacher_forcing=1.0, input_action_noise=0.5,
                      input_action_noise_on=on).predict(window)
    (ctx_model, given_model, actor_model), (ctx_gen, given_gen, actor_gen) = seen
    assert actor_model is None  # the actor reads what the generator reads: the noisy actions
    assert torch.equal(actor_gen, window["action"])  # the actor's copy: the window's clean actions
    for ctx, given in ((ctx_model, given_model), (ctx_gen, given_gen)):  # the generator's: noisy
        assert not torch.equal(ctx, window["action"][:, :3]) and not torch.equal(given, window["action"][:, 3:])
    ACVGObjective(Recorder(), PHASES["dual"], 3, teacher_forcing=1.0, input_action_noise_on="generator").predict(window)
    assert seen[-1][2] is None  # no noise: nothing to keep apart
    with pytest.raises(ValueError, match="input_action_noise_on"):
        ACVGObjective(Recorder(), PHASES["dual"], 3, input_action_noise_on="actor")
