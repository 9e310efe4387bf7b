"""Selective freezing: what a phase does not train is bit-identical after its steps, and each phase's
optimizers hold exactly the parameters it trains."""

import pytest
import torch

from acvg_rl.method.phases import PHASES, configure_trainable, phases_for
from acvg_rl.training.trainer import Trainer
from training_helpers import batch_sampler, tiny_discriminator, tiny_world_model, trainer_config


def _snapshot(module):
    return {k: v.detach().clone() for k, v in module.state_dict().items()}


def _run_one_step(phase: str, tmp_path):
    wm, disc = tiny_world_model(), tiny_discriminator()
    torch.manual_seed(0)
    trainer = Trainer(wm, disc, batch_sampler(), trainer_config(phases=[phase], steps={phase: 1}), tmp_path)
    before_g, before_a, before_d = _snapshot(wm.generator), _snapshot(wm.actor), _snapshot(disc)
    objective, params = trainer._setup_phase()
    trainer.train_step(objective, params)
    return trainer, wm, disc, before_g, before_a, before_d


def _changed(before, module):
    return any(not torch.equal(before[k], v) for k, v in module.state_dict().items())


def _unchanged(before, module):
    return all(torch.equal(before[k], v) for k, v in module.state_dict().items())


def test_actor_phase_leaves_every_generator_weight_bit_identical(tmp_path):
    trainer, wm, disc, before_g, before_a, before_d = _run_one_step("actor", tmp_path)
    assert _unchanged(before_g, wm.generator)  # parameters and buffers
    assert _unchanged(before_d, disc)
    assert _changed(before_a, wm.actor)
    assert not wm.generator.training and wm.actor.training  # the generator in inference mode
    assert all(not p.requires_grad for p in wm.generator.parameters())
    # the phase's optimizers hold only the actor's parameters
    assert set(trainer.optimizers) == {"actor"}
    held = {id(p) for g in trainer.optimizers["actor"].param_groups for p in g["params"]}
    assert held == {id(p) for p in wm.actor.parameters()}


def test_generator_phase_trains_generator_and_discriminator_only(tmp_path):
    trainer, wm, disc, before_g, before_a, before_d = _run_one_step("generator", tmp_path)
    assert _changed(before_g, wm.generator)
    assert _unchanged(before_a, wm.actor)
    assert set(trainer.optimizers) == {"generator", "discriminator"}
    held = {id(p) for g in trainer.optimizers["generator"].param_groups for p in g["params"]}
    assert held == {id(p) for p in wm.generator.parameters()}


def test_dual_phase_trains_both(tmp_path):
    trainer, wm, disc, before_g, before_a, _ = _run_one_step("dual", tmp_path)
    assert _changed(before_g, wm.generator) and _changed(before_a, wm.actor)
    assert set(trainer.optimizers) == {"generator", "actor", "discriminator"}


def test_phase_definitions_follow_the_paper():
    assert (PHASES["generator"].beta, PHASES["generator"].gamma, PHASES["generator"].action_mode) == (1, 0, "fixed")
    assert (PHASES["actor"].beta, PHASES["actor"].gamma, PHASES["actor"].action_mode) == (0, 1, "closed_loop")
    assert (PHASES["dual"].beta, PHASES["dual"].gamma, PHASES["dual"].action_mode) == (1, 1, "closed_loop")
    assert phases_for(True) == ["generator", "actor", "dual"] and phases_for(False) == ["generator"]


def test_configure_trainable_without_actor():
    wm = tiny_world_model("acvg_fa")
    params = configure_trainable(wm, PHASES["generator"])
    assert params["actor"] == [] and len(params["generator"]) == len(list(wm.generator.parameters()))


def test_actor_phase_gradients_reach_actor_through_the_frozen_generator(tmp_path):
    # In closed loop the actor's action feeds the generator, whose next latent feeds the actor again:
    # the gradient flows through frozen generator ops without touching generator weights.
    wm = tiny_world_model()
    configure_trainable(wm, PHASES["actor"])
    from acvg_rl.method.objective import ACVGObjective

    torch.manual_seed(0)
    losses = ACVGObjective(wm, PHASES["actor"], context_length=2, actor_through_generator=True)(batch_sampler()())
    assert set(losses.keys()) == {"loss_action"}
    losses["loss_action"].backward()
    assert all(p.grad is None for p in wm.generator.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in wm.actor.parameters())


@pytest.mark.parametrize("phase", ["generator", "dual"])
def test_phase_losses_have_the_paper_terms(phase):
    from acvg_rl.method.adversarial_loss import AdversarialLoss
    from acvg_rl.method.objective import ACVGObjective

    wm = tiny_world_model()
    losses = ACVGObjective(wm, PHASES[phase], 2, adversarial=AdversarialLoss(tiny_discriminator()))(batch_sampler()())
    expected = {"loss_frame", "loss_frame_gdl", "loss_flow", "loss_flow_gdl", "loss_adversarial",
                "discriminator_loss", "discriminator_loss_real", "discriminator_loss_fake"}
    if phase == "dual":
        expected.add("loss_action")
    assert set(losses.keys()) == expected
