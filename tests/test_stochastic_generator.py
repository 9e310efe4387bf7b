"""The latent-variable generator: its KL against a hand-computed value, causality of the posterior, sampling
from the prior, the objective's loss_kl, and the imagination env over it."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from acvg_rl.data.transforms import flow_maps
from acvg_rl.method import PHASES, ACVGObjective
from acvg_rl.world_model import ImaginationEnv, build_world_model
from training_helpers import K, SIZE, T, TINY, batch_sampler

Z = 3


def _model(stochastic_channels=Z):
    torch.manual_seed(0)
    return build_world_model("acvg", SIZE, 2, stochastic_channels=stochastic_channels, **TINY)


def _window(seed=0):
    torch.manual_seed(seed)
    frame = torch.rand(2, K + T, 3, SIZE, SIZE) * 2 - 1
    return TensorDict(frame=frame, flow=flow_maps(frame), action=torch.rand(2, K + T, 2) * 2 - 1,
                      batch_size=[2, K + T])


def _randomise(*convs):
    torch.manual_seed(1)
    for conv in convs:
        torch.nn.init.normal_(conv.weight, 0.0, 0.1)
        torch.nn.init.normal_(conv.bias, 0.0, 0.1)


def test_kl_matches_the_hand_computed_value():
    model = _model()
    window = _window()
    out = model.rollout(window[:, :K], T, "given", future_actions=window[:, K:].get("action"),
                        future_frames=window[:, K:].get("frame"))
    # both start at N(0, 1): no divergence
    assert out.get("kl").shape == (2, T) and out.get("kl").abs().max() == 0
    # posterior N(1, 1) against the prior N(0, 1): 1/2 per latent entry, z x (SIZE/8)^2 entries a step
    with torch.no_grad():
        model.generator.posterior.bias[:Z] = 1.0
    out = model.rollout(window[:, :K], T, "given", future_actions=window[:, K:].get("action"),
                        future_frames=window[:, K:].get("frame"))
    torch.testing.assert_close(out.get("kl"), torch.full((2, T), 0.5 * Z * (SIZE // 8) ** 2))


def test_a_posterior_step_reads_only_the_frame_it_predicts():
    model = _model()
    _randomise(model.generator.prior, model.generator.posterior)
    window = _window()
    future = window[:, K:].get("frame")

    def predict(frames):
        torch.manual_seed(5)  # the same draws of the noise
        return model.rollout(window[:, :K], T, "given", future_actions=window[:, K:].get("action"),
                             future_frames=frames).get("frame")

    base, changed = predict(future), future.clone()
    changed[:, 1] = -changed[:, 1]
    moved = (predict(changed) - base).flatten(2).abs().amax(-1).amax(0) > 0
    assert moved.tolist() == [False, True, True]  # x~_K does not see x_{K+1}; x~_{K+1} does


def test_the_prior_samples_futures():
    model = _model()
    _randomise(model.generator.prior)
    context = _window()[:, :K]
    torch.manual_seed(0)
    a = model.rollout(context, T, "closed_loop").get("frame")
    torch.manual_seed(0)
    b = model.rollout(context, T, "closed_loop").get("frame")
    c = model.rollout(context, T, "closed_loop").get("frame")
    torch.testing.assert_close(a, b)  # seeded: reproducible
    assert (a - c).abs().max() > 1e-4  # another draw: another future


def test_a_deterministic_generator_refuses_future_frames():
    model, window = _model(0), _window()
    with pytest.raises(ValueError, match="deterministic"):
        model.rollout(window[:, :K], T, "fixed", future_frames=window[:, K:].get("frame"))
    with pytest.raises(ValueError, match="stochastic_channels"):
        _model(-1)


def test_loss_kl_trains_the_prior_in_the_generator_phases_only():
    model = _model()
    with torch.no_grad():
        model.generator.posterior.bias[:Z] = 1.0
    batch = batch_sampler()()
    losses = ACVGObjective(model, PHASES["generator"], K)(batch)
    assert losses["loss_kl"].item() == pytest.approx(1e-4 * 0.5 * Z * (SIZE // 8) ** 2 * T)  # reduction "sum"
    losses["loss_kl"].backward()
    assert model.generator.prior.bias.grad.abs().sum() > 0
    assert "loss_kl" not in ACVGObjective(model, PHASES["actor"], K)(batch).keys()
    assert "loss_kl" in ACVGObjective(model, PHASES["dual"], K).out_keys


def test_imagination_env_over_a_stochastic_model():
    model = _model().requires_grad_(False)
    context = _window()[:, :K]
    env = ImaginationEnv(model, context_source=lambda n: context[:n], batch_size=[2])
    check_env_specs(env, seed=0)
    assert env.rollout(3).get(("next", "frame")).shape == (2, 3, 3, SIZE, SIZE)


def test_the_evaluation_scores_a_stochastic_model_reproducibly(tmp_path):
    from acvg_rl.evaluation.study import EvalOptions, run_study
    from synthetic import build_panning_dataset

    dataset = build_panning_dataset(tmp_path / "data", size=SIZE, test_window=K + T)
    model = _model()
    _randomise(model.generator.prior)
    options = EvalOptions(context=K, horizon=T, metrics=("psnr",), action_effect=False, interval_stride=0,
                          noise_sigma=0.0, progress=False)
    torch.manual_seed(123)
    first = run_study({"acvg": model}, dataset, options)[0]["results"]["acvg"]["psnr"]
    after = torch.rand(1)
    torch.manual_seed(123)
    assert run_study({"acvg": model}, dataset, options)[0]["results"]["acvg"]["psnr"] == first
    assert torch.equal(torch.rand(1), after)  # the caller's RNG is left as it was
