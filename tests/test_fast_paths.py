"""Speed options change nothing beyond their precision: channels_last equals the plain layout in float32,
and bf16 autocast stays within bf16 rounding of it."""

import copy

import pytest
import torch
from tensordict import TensorDict

from acvg_rl.data.transforms import flow_maps
from acvg_rl.method.objective import ACVGObjective
from acvg_rl.method.phases import PHASES, configure_trainable
from acvg_rl.world_model import build_world_model

KW = dict(widths=(4, 8, 8), convlstm_channels=8, actor_conv_channels=4, actor_mlp_widths=(8, 8), actor_dropout=0.0,
          output_mode="warp", action_head=True, activation="leaky_relu", convlstm_activation="tanh")


def _window():
    torch.manual_seed(3)
    frames = torch.rand(2, 6, 3, 16, 16) * 2 - 1
    return TensorDict(frame=frames, flow=flow_maps(frames), action=torch.rand(2, 6, 2), batch_size=[2, 6])


def _loss_and_grads(model, window, autocast=None):
    configure_trainable(model, PHASES["dual"])
    model.zero_grad(set_to_none=True)
    with torch.autocast("cpu", dtype=torch.bfloat16, enabled=autocast is not None):
        losses = ACVGObjective(model, PHASES["dual"], 3)(window)
    total = sum(v for k, v in losses.items() if k.startswith("loss_"))
    total.backward()
    return total.detach(), {n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None}


def _assert_same_loss_and_grads(reference, fast, window):
    """The fast path's dual-phase loss and every parameter's gradient equal the reference's in float32."""
    loss_a, grads_a = _loss_and_grads(reference, window)
    loss_b, grads_b = _loss_and_grads(fast, window)
    torch.testing.assert_close(loss_b, loss_a, rtol=1e-5, atol=1e-6)
    assert grads_a.keys() == grads_b.keys()
    for name in grads_a:
        torch.testing.assert_close(grads_b[name], grads_a[name], rtol=1e-4, atol=1e-6, msg=name)


def _models():
    torch.manual_seed(0)
    plain = build_world_model("acvg", 16, 2, **KW)
    with torch.no_grad():  # a trained-looking head, so the warp and the action head are exercised
        plain.generator.decoder.head.weight.normal_(0, 0.1)
    return plain, copy.deepcopy(plain).to(memory_format=torch.channels_last)


def test_channels_last_equals_the_plain_layout_in_float32():
    plain, nhwc = _models()
    window = _window()
    _assert_same_loss_and_grads(plain, nhwc, window)


@pytest.mark.skipif(not torch.ops.mkldnn._is_mkldnn_bf16_supported(), reason="no bf16 kernels on this CPU")
def test_bf16_autocast_loss_is_within_bf16_rounding():
    plain, nhwc = _models()
    window = _window()
    loss_fp32, _ = _loss_and_grads(plain, window)
    loss_bf16, grads = _loss_and_grads(nhwc, window, autocast=torch.bfloat16)
    assert abs(loss_bf16.item() - loss_fp32.item()) < 0.02 * abs(loss_fp32.item())  # bf16: 8 mantissa bits
    assert all(torch.isfinite(g).all() for g in grads.values())


def _reference_closed_loop(model, context, horizon):
    """Closed-loop frames and actions with direct generator.step / actor.step calls: no TensorDict at all."""
    frames, flows, actions = context["frame"], context["flow"], context["action"]
    gen, act = model.generator.init_state(frames.shape[0]), model.actor.init_state(frames.shape[0])
    for t in range(frames.shape[1] - 1):
        gen = model.generator.observe(frames[:, t], flows[:, t], actions[:, t], gen)
        act = model.actor.observe(actions[:, t], act)
    frame, flow, action = frames[:, -1], flows[:, -1], actions[:, -1]
    out_frames, out_actions = [], []
    for _ in range(horizon):
        out_actions.append(action)
        x_next, latent, gen = model.generator.step(frame, flow, action, gen)
        action, act = model.actor.step(action, latent, act)
        frame, flow = x_next, x_next - frame
        out_frames.append(x_next)
    return torch.stack(out_frames, 1), torch.stack(out_actions[1:] + [action], 1)


@pytest.mark.parametrize("channels_last", [False, True])
def test_rollout_fast_path_equals_plain_network_calls(channels_last):
    """The rollout's step (WorldModelStep.transition: keys resolved once, per-key stacking) gives the frames
    and actions of direct network calls, in either layout, and its TensorDictModule forward the same state."""
    plain, nhwc = _models()
    model = (nhwc if channels_last else plain).eval()
    context = _window()[:, :4]
    with torch.inference_mode():
        frames, actions = _reference_closed_loop(plain.eval(), context, 5)
        out = model.rollout(context, 5)
        torch.testing.assert_close(out["frame"], frames, rtol=1e-5, atol=1e-5)
        torch.testing.assert_close(out["action_pred"], actions, rtol=1e-5, atol=1e-5)
        # forward (what the env runs) writes under "next" what transition returns
        state = model.init_state(context)
        td = state.clone().set("action", state["action_pred"])
        nxt = model.step_module()(td)["next"]
        direct = model.step_module().transition(state, state["action_pred"])
        assert set(nxt.keys(True, True)) == set(direct.keys(True, True)) == set(model.state_keys)
        for key in model.state_keys:
            torch.testing.assert_close(nxt[key], direct[key], rtol=0, atol=0)
        torch.testing.assert_close(direct["frame"], out["frame"][:, 1], rtol=0, atol=0)


@pytest.mark.parametrize("channels_last", [False, True])
def test_action_head_equals_the_weighted_sum_of_its_maps(channels_last):
    """Decoder._action_head (weights combined per sample, one batched matmul) = the head conv's (1 + m) map
    groups summed with weights (1, a_1, .., a_m), values and gradients, in either layout."""
    from acvg_rl.models.blocks import Decoder

    torch.manual_seed(1)
    dec = Decoder(16, (4, 8), 3, output_mode="warp", action_dim=2)
    with torch.no_grad():
        dec.head.weight.normal_(0, 0.5)
        dec.head.bias.normal_(0, 0.5)
    z = torch.randn(3, 4 + 3, 8, 8)
    action = torch.randn(3, 2, requires_grad=True)
    if channels_last:
        dec, z = dec.to(memory_format=torch.channels_last), z.contiguous(memory_format=torch.channels_last)
    maps = dec.head(z).reshape(3, 3, dec.head_out, 8, 8)  # [B, 1 + m, head_out, H, W]
    coeff = torch.cat([torch.ones(3, 1), action], dim=1)
    reference = (maps * coeff[:, :, None, None, None]).sum(1)
    fast = dec._action_head(z, action)
    torch.testing.assert_close(fast, reference, rtol=1e-5, atol=1e-5)
    grads_ref = torch.autograd.grad(reference.square().sum(), [action, dec.head.weight, dec.head.bias])
    grads_fast = torch.autograd.grad(fast.square().sum(), [action, dec.head.weight, dec.head.bias])
    for a, b in zip(grads_fast, grads_ref):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("name", ["acvg", "vanet"])
@pytest.mark.parametrize("channels_last", [False, True])
def test_grouped_encoders_equal_running_each_encoder(name, channels_last):
    # The content and motion encoders (and VANet's second motion path) run as one grouped convolution per
    # stage; values and every parameter's gradient must be those of running each encoder on its own.
    torch.manual_seed(0)
    grouped = build_world_model(name, 16, 2, **KW)
    with torch.no_grad():
        grouped.generator.decoder.head.weight.normal_(0, 0.1)
    if channels_last:
        grouped = grouped.to(memory_format=torch.channels_last)
    separate = copy.deepcopy(grouped)
    assert grouped.generator.grouped_encoders
    separate.generator.grouped_encoders = False
    window = _window()
    _assert_same_loss_and_grads(separate, grouped, window)


def test_encoders_are_not_grouped_when_their_shapes_differ():
    # the action joined to the motion encoder's input gives it more input channels than the content encoder
    assert not build_world_model("acvg", 16, 2, **{**KW, "action_join": "input"}).generator.grouped_encoders
    assert not build_world_model("acvg", 16, 2, **{**KW, "norm": "group"}).generator.grouped_encoders


@pytest.mark.parametrize("name, extra", [("acvg", {}), ("vanet", {}), ("acpnet", {"action_join": "input"})])
def test_candidates_from_one_state_are_encoded_once(name, extra):
    """A planner's candidates share their first imagined step's frame, flow and state: the generator encodes one
    row for all (unless its encoders read the action) and predicts what it predicts row by row."""
    kw = {k: v for k, v in KW.items() if name == "acvg" or not k.startswith("actor")}
    torch.manual_seed(0)
    generator = build_world_model(name, 16, 2, **kw, **extra).generator.eval()
    b = 4
    frame, flow = (torch.rand(1, 3, 16, 16) * 2 - 1).expand(b, -1, -1, -1), (torch.rand(1, 3, 16, 16) * 0.1).expand(b, -1, -1, -1)
    state = tuple(torch.randn_like(s).expand_as(s).clone() for s in generator.init_state(1))
    state = tuple(s.expand(b, *s.shape[1:]).clone() for s in state)
    action = torch.rand(b, 2) * 2 - 1
    seen, encode = [], generator._encode
    generator._encode = lambda frame, *a: seen.append(frame.shape[0]) or encode(frame, *a)
    with torch.no_grad():
        shared = generator.step(frame, flow, action, state)
        rows = [generator.step(frame[i:i + 1], flow[i:i + 1], action[i:i + 1], tuple(s[i:i + 1] for s in state))
                for i in range(b)]
    assert seen[0] == (b if extra.get("action_join") == "input" else 1)
    for got, want in zip([shared[0], shared[1], *shared[2]], zip(*[[r[0], r[1], *r[2]] for r in rows])):
        torch.testing.assert_close(got, torch.cat(want), atol=1e-5, rtol=1e-5)
    # rows that differ, or a graph being recorded (training), are encoded row by row
    seen.clear()
    with torch.no_grad():
        generator.step(frame + torch.arange(b).reshape(b, 1, 1, 1) / b, flow, action, state)
    generator.step(frame, flow, action, state)
    assert seen == [b, b]
