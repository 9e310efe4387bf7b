"""ACVGWorldModel.rollout: action modes, causality, action sensitivity, stepwise = batched, gradients."""

import pytest
import torch
from tensordict import TensorDict

from acvg_rl.models import ACTION_CONDITIONED, MODEL_NAMES
from acvg_rl.world_model import build_world_model

TINY = {"widths": (4, 8, 16), "encoder_kernels": (3, 3, 3)}
S, K, T = 32, 3, 4


def make_context(batch: int = 2, k: int = K) -> TensorDict:
    frames = torch.rand(batch, k, 3, S, S) * 2 - 1
    flow = torch.zeros_like(frames)
    flow[:, 1:] = frames[:, 1:] - frames[:, :-1]
    return TensorDict({"frame": frames, "flow": flow, "action": torch.randn(batch, k, 2)}, [batch, k])


def model(name: str):
    return build_world_model(name, image_size=S, **TINY).eval()


@pytest.fixture(scope="module")
def models():
    torch.manual_seed(0)
    return {name: model(name) for name in MODEL_NAMES}


def test_action_modes_pairing(models):
    ctx, future = make_context(), torch.randn(2, T, 2)
    acvg = models["acvg"]
    fixed = acvg.rollout(ctx, T, "fixed")
    torch.testing.assert_close(fixed["action"], ctx["action"][:, -1:].expand(-1, T, -1))
    given = acvg.rollout(ctx, T, "given", future_actions=future)
    torch.testing.assert_close(given["action"], future)
    closed = acvg.rollout(ctx, T, "closed_loop")
    torch.testing.assert_close(closed["action"], closed["action_pred"])
    # a~_K comes from the context alone, so it is the same in every mode; so is x~_K.
    torch.testing.assert_close(closed["action_pred"][:, 0], given["action_pred"][:, 0])
    torch.testing.assert_close(closed["frame"][:, 0], fixed["frame"][:, 0])
    # Playing the actor's own predictions as given actions reproduces the closed loop.
    replay = acvg.rollout(ctx, T, "given", future_actions=closed["action"])
    torch.testing.assert_close(replay["frame"], closed["frame"])
    # Without an actor, closed_loop holds a_{K-1}.
    fa = models["acvg_fa"]
    torch.testing.assert_close(fa.rollout(ctx, T)["frame"], fa.rollout(ctx, T, "fixed")["frame"])


def test_flow_is_frame_difference(models):
    ctx = make_context()
    out = models["mcnet"].rollout(ctx, T)
    torch.testing.assert_close(out["flow"][:, 0], out["frame"][:, 0] - ctx["frame"][:, -1])
    torch.testing.assert_close(out["flow"][:, 1:], out["frame"][:, 1:] - out["frame"][:, :-1])


@pytest.mark.parametrize("name", ["acvg", "acpnet", "vanet", "mcnet"])
def test_causal_in_given_actions(models, name):
    """x~_{K+i} and a~_{K+i} depend on given actions a_K..a_{K+i-1} only."""
    wm, ctx = models[name], make_context()
    future = torch.randn(2, T, 2)
    base = wm.rollout(ctx, T, "given", future_actions=future)
    for j in range(T):
        changed = future.clone()
        changed[:, j:] += 3.0
        out = wm.rollout(ctx, T, "given", future_actions=changed)
        torch.testing.assert_close(out["frame"][:, :j + 1], base["frame"][:, :j + 1], rtol=0, atol=0)
        if wm.has_actor:
            torch.testing.assert_close(out["action_pred"][:, :j + 1], base["action_pred"][:, :j + 1], rtol=0, atol=0)


@pytest.mark.parametrize("name", ["acvg", "vanet", "linear"])
def test_causal_in_context(models, name):
    """Warm-up predictions: x~_{t+1} from the generator's step t ignores frames, flows, actions after t."""
    gen, ctx = models[name].generator, make_context(1, 5)

    def one_step_predictions(c):
        state, preds = gen.init_state(1), []
        for t in range(5):
            nxt, _, state = gen.step(c["frame"][:, t], c["flow"][:, t], c["action"][:, t], state)
            preds.append(nxt)
        return torch.stack(preds, 1)

    base = one_step_predictions(ctx)
    for t in range(4):
        changed = ctx.clone()
        changed["frame"][:, t + 1:] = torch.rand_like(changed["frame"][:, t + 1:])
        changed["flow"][:, t + 1:] = torch.rand_like(changed["flow"][:, t + 1:])
        changed["action"][:, t + 1:] += 3.0
        out = one_step_predictions(changed)
        torch.testing.assert_close(out[:, :t + 1], base[:, :t + 1], rtol=0, atol=0)
        assert not torch.equal(out[:, t + 1], base[:, t + 1])
    # The rollout of a truncated context equals the warm-up of the full one up to that point.
    short = models[name].rollout(ctx[:, :3], 1, "fixed")
    torch.testing.assert_close(short["frame"][:, 0], base[:, 2])


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_action_sensitivity(models, name):
    wm, ctx = models[name], make_context()
    a = wm.rollout(ctx, T, "given", future_actions=torch.zeros(2, T, 2))
    b = wm.rollout(ctx, T, "given", future_actions=torch.full((2, T, 2), 2.0))
    torch.testing.assert_close(a["frame"][:, 0], b["frame"][:, 0], rtol=0, atol=0)  # x~_K: context only
    if name in ACTION_CONDITIONED:
        assert (a["frame"][:, 1:] - b["frame"][:, 1:]).abs().amax(dim=(2, 3, 4)).min() > 1e-6
    else:
        torch.testing.assert_close(a["frame"], b["frame"], rtol=0, atol=0)
    # The last context action a_{K-1} already shapes x~_K for action-conditioned models.
    ctx2 = ctx.clone()
    ctx2["action"][:, -1] += 2.0
    c = wm.rollout(ctx2, 1, "fixed")["frame"]
    assert (not torch.equal(c, a["frame"][:, :1])) == (name in ACTION_CONDITIONED)


@pytest.mark.parametrize("name", ["acvg", "vanet", "copy_last"])
@pytest.mark.parametrize("mode", ["closed_loop", "fixed", "given"])
def test_stepwise_equals_batched(models, name, mode):
    wm, ctx = models[name], make_context()
    future = torch.randn(2, T, 2) if mode == "given" else None
    batched = wm.rollout(ctx, T, mode, future_actions=future)
    state = wm.init_state(ctx)
    frames, actions = [state["frame"]], []
    for i in range(T):
        if mode == "given":
            action = future[:, i]
        elif mode == "fixed" or not wm.has_actor:
            action = state["held_action"]
        else:
            action = state["action_pred"]
        actions.append(action)
        if i < T - 1:
            state, pred = wm.step(state.clone(), None if mode == "closed_loop" else action)
            frames.append(pred["frame"])
    torch.testing.assert_close(torch.stack(frames, 1), batched["frame"])
    torch.testing.assert_close(torch.stack(actions, 1), batched["action"])


def test_leading_dims_and_unbatched(models):
    wm = models["acvg"]
    ctx = make_context(6)
    flat = wm.rollout(ctx, 2)
    nested = wm.rollout(ctx.reshape(2, 3, K), 2)
    assert nested.batch_size == (2, 3, 2)
    torch.testing.assert_close(nested.reshape(6, 2)["frame"], flat["frame"])
    single = wm.rollout(ctx[0], 2)
    assert single.batch_size == (2,)
    torch.testing.assert_close(single["frame"], flat["frame"][0])


def test_resume_from_state(models):
    wm = models["vanet"]
    state = wm.init_state(make_context())
    a, _ = wm.step(state.clone())
    b, _ = wm.step(state.clone())
    torch.testing.assert_close(a["frame"], b["frame"], rtol=0, atol=0)
    assert set(state.keys(True, True)) == {k if isinstance(k, str) else tuple(k) for k in wm.state_keys}


def test_gradients_flow():
    torch.manual_seed(0)
    wm = model("acvg")
    ctx = make_context()
    # Phase 1: fixed mode trains the generator.
    wm.rollout(ctx, 3, "fixed")["frame"].square().mean().backward()
    assert wm.generator.decoder.head.weight.grad.abs().sum() > 0
    wm.zero_grad()
    # Phase 2/3: the closed loop carries gradients into the actor, through the frames too.
    out = wm.rollout(ctx, 3, "closed_loop")
    out["action"].square().mean().backward(retain_graph=True)
    assert wm.actor.mlp[0].weight.grad.abs().sum() > 0
    wm.zero_grad()
    out["frame"][:, -1].square().mean().backward()
    assert wm.actor.mlp[0].weight.grad.abs().sum() > 0  # a~_t fed back into the generator
    assert wm.generator.motion["velocity"].lstm.cells[0].conv.weight.grad.abs().sum() > 0


def test_rollout_errors(models):
    wm, ctx = models["acvg"], make_context()
    with pytest.raises(ValueError, match="action_mode"):
        wm.rollout(ctx, 2, "open")
    with pytest.raises(ValueError, match="needs future_actions"):
        wm.rollout(ctx, 2, "given")
    with pytest.raises(ValueError, match="future_actions must be"):
        wm.rollout(ctx, 3, "given", future_actions=torch.zeros(2, 2, 2))
    with pytest.raises(ValueError, match="only read"):
        wm.rollout(ctx, 2, "fixed", future_actions=torch.zeros(2, 2, 2))
    with pytest.raises(KeyError, match="lacks"):
        wm.rollout(ctx.exclude("flow"), 2)
    with pytest.raises(ValueError, match="context 'frame'"):
        build_world_model("acvg", image_size=64, **TINY).rollout(ctx, 2)


@pytest.mark.parametrize("name", ["acvg", "vanet", "copy_last"])
def test_every_step_runs_the_step_module(models, name):
    """rollout, step and the env all step through WorldModelStep, i.e. the networks' TensorDictModules:
    the generator's (and actor's) forward, which only their td_module() calls, runs once per step."""
    from acvg_rl.world_model import ImaginationEnv, WorldModelStep

    wm, ctx = models[name], make_context()
    calls = {"generator": 0, "actor": 0}
    hooks = [getattr(wm, n).register_forward_hook(lambda *_, n=n: calls.__setitem__(n, calls[n] + 1))
             for n in calls if getattr(wm, n) is not None]
    try:
        wm.rollout(ctx, T)  # the last context step, then T - 1 predicted ones
        assert calls == {"generator": T, "actor": T if wm.has_actor else 0}
        env = ImaginationEnv(wm, ctx)
        assert isinstance(env.world_model, WorldModelStep)
        calls.update(generator=0, actor=0)
        with torch.no_grad():
            env.rollout(T - 1)  # reset (the last context step) + T - 1 steps
        assert calls == {"generator": T, "actor": T if wm.has_actor else 0}
    finally:
        for h in hooks:
            h.remove()
    assert not any(k.startswith("_") or "step" in k for k in wm.state_dict())  # registered once only


def _record_actor_actions(actor) -> list:
    """The action the actor's LSTMCell reads at each warm-up and predicted step, in order."""
    seen = []
    observe = actor.observe
    actor.observe = lambda action, state: (seen.append(action.clone()), observe(action, state))[1]
    handle = actor.register_forward_pre_hook(lambda module, args: seen.append(args[0].clone()))
    return seen, handle


@pytest.mark.parametrize("mode", ["given", "closed_loop", "fixed"])
def test_actor_actions_are_what_the_actor_reads_and_only_it(mode):
    """A clean copy of the recorded actions for the actor: the generator's frames are those of the perturbed
    actions, the actor reads the copy wherever the generator reads a recorded action, its own predictions else."""
    torch.manual_seed(0)
    acvg = model("acvg")
    ctx, future = make_context(), torch.randn(2, T, 2)
    noisy_ctx = ctx.clone()
    noisy_ctx.set("action", ctx["action"] + 0.5 * torch.randn_like(ctx["action"]))
    noisy_future = future + 0.5 * torch.randn_like(future)
    clean = torch.cat([ctx["action"], future], 1)
    mask = torch.tensor([[True, False, True, False], [False, True, True, False]]) if mode != "given" else None
    kwargs = {"future_actions": noisy_future, "teacher_mask": mask} if mode != "given" else {"future_actions": noisy_future}
    plain = acvg.rollout(noisy_ctx, T, mode, **kwargs)
    seen, handle = _record_actor_actions(acvg.actor)
    try:
        split = acvg.rollout(noisy_ctx, T, mode, actor_actions=clean, **kwargs)
    finally:
        handle.remove()
        del acvg.actor.observe
    # The generator read the same actions (in the closed loop, the actor's predictions feed it after x~_K).
    last = 1 if mode == "closed_loop" else T
    torch.testing.assert_close(split["frame"][:, :last], plain["frame"][:, :last])
    if mode != "closed_loop":
        torch.testing.assert_close(split["action"], plain["action"])
    assert len(seen) == K + T - 1
    for t in range(K):
        torch.testing.assert_close(seen[t], ctx["action"][:, t])
    for i in range(T - 1):
        if mode == "given":
            expected = future[:, i]
        else:
            own = split["action_pred"][:, i] if mode == "closed_loop" else ctx["action"][:, -1]
            expected = torch.where(mask[:, i, None], future[:, i], own)
        torch.testing.assert_close(seen[K + i], expected)
    assert not torch.allclose(split["action_pred"][:, 1:], plain["action_pred"][:, 1:])


def test_actor_actions_errors(models):
    ctx = make_context()
    with pytest.raises(ValueError, match="no actor"):
        models["acvg_fa"].rollout(ctx, T, actor_actions=torch.zeros(2, K + T, 2))
    with pytest.raises(ValueError, match=r"actor_actions must be \[2, >= 7, 2\]"):
        models["acvg"].rollout(ctx, T, actor_actions=torch.zeros(2, K + T - 1, 2))
