"""The objective's choices: teacher forcing, separate gradients in the dual phase, the loss reduction, the
learning-rate schedule and the margin rule's reach."""

import math

import pytest
import torch
from tensordict import TensorDict

from acvg_rl.method.objective import ACVGObjective
from acvg_rl.method.phases import PHASES, configure_trainable
from acvg_rl.training.trainer import Trainer, lr_factor
from training_helpers import K, T, batch_sampler, tiny_discriminator, tiny_world_model, trainer_config


def _window(seed: int = 0) -> TensorDict:
    torch.manual_seed(seed)
    return batch_sampler(batch_size=3)()


def test_teacher_mask_feeds_the_true_action_exactly_where_set():
    wm = tiny_world_model().eval()
    w = _window()
    ctx, future = w[:, :K], w[:, K:]["action"]
    mask = torch.tensor([[True, False, True], [False, False, False], [True, True, True]])
    out = wm.rollout(ctx, T, "fixed", future_actions=future, teacher_mask=mask)
    held = ctx["action"][:, -1:].expand(-1, T, -1)
    torch.testing.assert_close(out["action"], torch.where(mask[..., None], future, held))
    # all True equals the "given" mode; in closed loop the unmasked steps take the actor's prediction
    full = wm.rollout(ctx, T, "closed_loop", future_actions=future, teacher_mask=torch.ones(3, T, dtype=torch.bool))
    torch.testing.assert_close(full["frame"], wm.rollout(ctx, T, "given", future_actions=future)["frame"])
    closed = wm.rollout(ctx, T, "closed_loop", future_actions=future, teacher_mask=torch.zeros(3, T, dtype=torch.bool))
    torch.testing.assert_close(closed["action"], closed["action_pred"])


def test_teacher_mask_of_the_wrong_shape_is_refused():
    wm = tiny_world_model().eval()
    w = _window()
    with pytest.raises(ValueError, match="teacher_mask"):
        wm.rollout(w[:, :K], T, "fixed", future_actions=w[:, K:]["action"], teacher_mask=torch.ones(3, T + 1).bool())


@pytest.mark.parametrize("teacher_forcing, expected", [(0.0, "held"), (1.0, "true")])
def test_generator_phase_objective_feeds_held_or_true_actions(teacher_forcing, expected):
    wm = tiny_world_model()
    configure_trainable(wm, PHASES["generator"])
    w = _window()
    td = ACVGObjective(wm, PHASES["generator"], K, teacher_forcing=teacher_forcing).predict(w)
    target = w[:, K:]["action"] if expected == "true" else w[:, K - 1:K]["action"].expand(-1, T, -1)
    torch.testing.assert_close(td["pred", "action"], target)


def test_teacher_forcing_is_off_in_the_actor_phase():
    wm = tiny_world_model()
    configure_trainable(wm, PHASES["actor"])
    td = ACVGObjective(wm, PHASES["actor"], K, teacher_forcing=1.0).predict(_window())
    torch.testing.assert_close(td["pred", "action"], td["pred", "action_pred"])  # its own closed loop


def _grads(wm, phase, separate, term):
    configure_trainable(wm, PHASES[phase])
    losses = ACVGObjective(wm, PHASES[phase], K, separate_gradients=separate)(_window())
    wm.zero_grad(set_to_none=True)
    losses[term].backward()
    norm = lambda m: sum(p.grad.abs().sum().item() for p in m.parameters() if p.grad is not None)  # noqa: E731
    return norm(wm.generator), norm(wm.actor)


def test_separate_gradients_keep_each_loss_on_its_own_network():
    wm = tiny_world_model()
    gen, act = _grads(wm, "dual", True, "loss_frame")
    assert gen > 0 and act == 0  # the frame loss does not train the actor through the fed-back action
    gen, act = _grads(wm, "dual", True, "loss_action")
    assert gen == 0 and act > 0  # the action loss does not train the generator through the latent
    # the joint backward (the default) lets both losses reach both networks
    gen, act = _grads(wm, "dual", False, "loss_frame")
    assert gen > 0 and act > 0
    gen, act = _grads(wm, "dual", False, "loss_action")
    assert gen > 0 and act > 0



def test_actor_phase_without_the_generator_path_equals_the_actor_on_fixed_latents():
    """actor_through_generator=False: the same closed-loop forward, no graph through the frozen generator, and
    the actor's gradient that of its own recurrence over the (constant) latents, computed here by hand."""
    wm = tiny_world_model()
    configure_trainable(wm, PHASES["actor"])
    wm.actor.eval()  # no dropout: the two passes below must see the same network
    w = _window()
    grads, losses = {}, {}
    for through in (True, False):
        objective = ACVGObjective(wm, PHASES["actor"], K, actor_through_generator=through)
        td = objective.predict(w)
        assert td["pred", "frame"].requires_grad == through  # isolated: the generator kept no graph
        loss = objective(td)["loss_action"]
        wm.zero_grad(set_to_none=True)
        loss.backward()
        grads[through] = [p.grad.clone() for p in wm.actor.parameters()]
        losses[through], latents = loss.detach(), td["pred", "latent"].detach()
    torch.testing.assert_close(losses[True], losses[False])  # the forward is unchanged
    # by hand: the actor over its context, then closed loop on its own predictions, reading the latents
    actions = w["action"]
    state = wm.actor.init_state(actions.shape[0])
    for t in range(K - 1):
        state = wm.actor.observe(actions[:, t], state)
    action, preds = actions[:, K - 1], []
    for i in range(T):
        action, state = wm.actor.step(action, latents[:, i], state)
        preds.append(action)
    reference = (torch.stack(preds, 1) - actions[:, K:]).pow(2).sum(-1).mean(0).sum()
    wm.zero_grad(set_to_none=True)
    reference.backward()
    for got, want in zip(grads[False], [p.grad for p in wm.actor.parameters()]):
        torch.testing.assert_close(got, want)
    # through the generator, the action error of later steps also reaches earlier predictions by the frames
    assert any(not torch.allclose(a, b) for a, b in zip(grads[True], grads[False]))


def test_lr_factor_warmup_then_cosine_by_hand():
    assert lr_factor(0, 100, "constant") == 1.0
    assert lr_factor(0, 100, "cosine", warmup=10) == pytest.approx(0.1)
    assert lr_factor(9, 100, "cosine", warmup=10) == pytest.approx(1.0)
    # halfway through the decay: min + (1 - min) / 2
    assert lr_factor(55, 100, "cosine", warmup=10, min_ratio=0.05) == pytest.approx(0.05 + 0.95 * 0.5)
    assert lr_factor(100, 100, "cosine", min_ratio=0.05) == pytest.approx(0.05)
    assert lr_factor(25, 100, "cosine", min_ratio=0.0) == pytest.approx(0.5 * (1 + math.cos(math.pi / 4)))
    with pytest.raises(ValueError, match="schedule"):
        lr_factor(0, 10, "linear")


def test_trainer_applies_the_schedule_to_every_optimizer(tmp_path):
    wm, disc = tiny_world_model(), tiny_discriminator()
    trainer = Trainer(wm, disc, batch_sampler(), trainer_config(phases=["generator"], steps={"generator": 4},
                                                                lr_schedule="cosine", warmup_steps=2), tmp_path)
    objective, params = trainer._setup_phase()
    trainer.train_step(objective, params)  # step 0 of 4: warm-up 1/2
    for opt in trainer.optimizers.values():
        assert opt.param_groups[0]["lr"] == pytest.approx(1e-3 * 0.5)


def test_trainer_builds_the_reconstruction_loss_it_is_configured_with(tmp_path):
    wm, disc = tiny_world_model(), tiny_discriminator()
    config = trainer_config(phases=["generator"], steps={"generator": 1}, gdl_weight=0.25,
                            step_weighting="inverse_error", loss_reduction="mean")
    objective, _ = Trainer(wm, disc, batch_sampler(), config, tmp_path)._setup_phase()
    rec = objective.reconstruction
    assert (rec.weight_gdl, rec.step_weighting, rec.reduction) == (0.25, "inverse_error", "mean")


def test_actor_lr_sets_only_the_actors_optimizer(tmp_path):
    wm, disc = tiny_world_model(), tiny_discriminator()
    trainer = Trainer(wm, disc, batch_sampler(), trainer_config(phases=["dual"], steps={"dual": 2}, actor_lr=2e-4),
                      tmp_path)
    objective, params = trainer._setup_phase()
    before = {name: [p.detach().clone() for p in ps] for name, ps in params.items()}
    trainer.train_step(objective, params)
    assert trainer.optimizers["actor"].param_groups[0]["lr"] == pytest.approx(2e-4)
    assert trainer.optimizers["generator"].param_groups[0]["lr"] == pytest.approx(1e-3)
    assert trainer.optimizers["discriminator"].param_groups[0]["lr"] == pytest.approx(1e-3)
    # Adam's first step moves every weight with a gradient by about lr: the actor's 5x less
    moved = {name: max((p - b).abs().max().item() for p, b in zip(params[name], before[name])) for name in before}
    assert moved["actor"] == pytest.approx(2e-4, rel=0.05)
    assert moved["generator"] == pytest.approx(1e-3, rel=0.05)


def test_margin_rule_skipping_the_generator_freezes_the_model(tmp_path, monkeypatch):
    import acvg_rl.training.trainer as trainer_module
    monkeypatch.setattr(trainer_module, "margin_rule", lambda real, fake, margin: (True, False))
    for skip in (True, False):
        wm, disc = tiny_world_model(), tiny_discriminator()
        before = {k: v.clone() for k, v in wm.generator.state_dict().items()}
        trainer = Trainer(wm, disc, batch_sampler(), trainer_config(phases=["generator"], steps={"generator": 1},
                                                                    margin_skips_generator=skip), tmp_path / str(skip))
        objective, params = trainer._setup_phase()
        trainer.train_step(objective, params)
        unchanged = all(torch.equal(before[k], v) for k, v in wm.generator.state_dict().items())
        assert unchanged == skip


def test_phase_lengths_in_windows_or_in_clips_by_hand():
    from omegaconf import OmegaConf

    from acvg_rl.training.setup import phase_steps
    phases = OmegaConf.create({"generator": {"iterations": None, "epochs": 2}, "actor": {"iterations": 7}})
    # 16800 frames / 15-frame windows / batch 8 = 140 steps an epoch; 360 clips / 8 = 45 (the official epoch)
    assert phase_steps(phases, ["generator", "actor"], 16800, 15, 8, 1) == {"generator": 280, "actor": 7}
    assert phase_steps(phases, ["generator"], 16800, 15, 8, 1, num_train_clips=360, epoch_unit="clips") == {
        "generator": 90}
    with pytest.raises(ValueError, match="epoch_unit"):
        phase_steps(phases, ["generator"], 16800, 15, 8, 1, epoch_unit="frames")


def test_phase_end_checkpoints_survive_the_rotation(tmp_path):
    from acvg_rl.training.checkpoint import list_checkpoints, load_checkpoint_file
    wm, disc = tiny_world_model(), tiny_discriminator()
    config = trainer_config(steps={"generator": 2, "actor": 2, "dual": 2}, keep_checkpoints=1, checkpoint_every=1)
    Trainer(wm, disc, batch_sampler(), config, tmp_path).run()
    assert len(list_checkpoints(tmp_path)) == 1
    for done, following in (("generator", "actor"), ("actor", "dual"), ("dual", "done")):
        state = load_checkpoint_file(tmp_path / f"end_of_{done}.pt")  # hashed, weights_only
        assert state["phase"] == following and state["step"] == 0
