"""Networks: shapes at 64 and 128, every model name, tensordict wrappers, registry errors."""

import pytest
import torch
from tensordict import TensorDict

from acvg_rl.models import (
    ACTION_CONDITIONED,
    MODEL_NAMES,
    PARAMETER_FREE,
    Actor,
    ConvLSTM,
    Generator,
    build_discriminator,
)
from acvg_rl.world_model import build_world_model

TINY = {"widths": (4, 8, 16), "encoder_kernels": (3, 3, 3)}


def make_context(batch: int, k: int, size: int, action_dim: int = 2) -> TensorDict:
    frames = torch.rand(batch, k, 3, size, size) * 2 - 1
    flow = torch.zeros_like(frames)
    flow[:, 1:] = frames[:, 1:] - frames[:, :-1]
    return TensorDict({"frame": frames, "flow": flow, "action": torch.randn(batch, k, action_dim)}, [batch, k])


def test_default_acvg_shapes_64():
    """The official configuration (32/64/128 widths, ConvLSTM 128, 1/8 bottleneck) at 64x64."""
    wm = build_world_model("acvg", image_size=64).eval()
    assert wm.generator.latent_shape == (128, 8, 8)
    assert wm.generator.motion["velocity"].lstm.hidden_channels == (128,)
    with torch.no_grad():
        out = wm.rollout(make_context(1, 2, 64), horizon=2)
    assert out.batch_size == (1, 2)
    assert out["frame"].shape == (1, 2, 3, 64, 64)
    assert out["latent"].shape == (1, 2, 128, 8, 8)
    assert out["action"].shape == (1, 2, 2)


@pytest.mark.parametrize("name", MODEL_NAMES)
@pytest.mark.parametrize("size,batch", [(64, 1), (64, 2), (128, 2)])
def test_every_model_shapes(name, size, batch):
    wm = build_world_model(name, image_size=size, **TINY).eval()
    with torch.no_grad():
        out = wm.rollout(make_context(batch, 2, size), horizon=2)
    assert out.batch_size == (batch, 2)
    assert out["frame"].shape == (batch, 2, 3, size, size)
    assert out["flow"].shape == (batch, 2, 3, size, size)
    assert out["action"].shape == (batch, 2, 2)
    assert out["frame"].abs().max() <= 1.0
    assert wm.has_actor == (name == "acvg")
    assert wm.action_conditioned == (name in ACTION_CONDITIONED)
    if name in PARAMETER_FREE:
        assert sum(p.numel() for p in wm.parameters()) == 0
        assert "latent" not in out.keys()
    else:
        assert out["latent"].shape == (batch, 2, 16, size // 8, size // 8)
    if wm.has_actor:
        assert out["action_pred"].shape == (batch, 2, 2)


def test_generator_step_and_td_module():
    gen = Generator(image_size=32, convlstm_layers=2, **TINY)
    assert gen.state_names == ("velocity_h0", "velocity_c0", "velocity_h1", "velocity_c1")
    state = gen.init_state(2)
    frame, flow, action = torch.rand(2, 3, 32, 32), torch.zeros(2, 3, 32, 32), torch.zeros(2, 2)
    nxt, latent, new_state = gen.step(frame, flow, action, state)
    assert nxt.shape == (2, 3, 32, 32) and latent.shape == (2, 16, 4, 4)
    assert [s.shape for s in new_state] == [(2, 16, 4, 4)] * 4
    td = TensorDict({"frame": frame, "flow": flow, "action": action,
                     "generator": dict(zip(gen.state_names, state))}, [2])
    gen.td_module()(td)
    torch.testing.assert_close(td["next", "frame"], nxt)
    torch.testing.assert_close(td["next", "generator", "velocity_c1"], new_state[3])
    # Leading dims: a [2, 3] batch through the flat forward equals the per-sample step.
    td6 = td.select("frame", "flow", "action", "generator").unsqueeze(1).expand(2, 3).clone()
    gen.td_module()(td6)
    torch.testing.assert_close(td6["next", "frame"][:, 1], nxt)


@pytest.mark.parametrize("join", ["bottleneck", "input"])
@pytest.mark.parametrize("name", ["acvg", "acpnet"])
def test_action_join(name, join):
    wm = build_world_model(name, image_size=32, action_join=join, **TINY)
    gen = wm.generator
    path_conv = (gen.motion["velocity"].encoder if name == "acvg" else gen.content).stages[0][0]
    assert path_conv.in_channels == 3 + (2 if join == "input" else 0)
    out = wm.rollout(make_context(1, 2, 32), horizon=2, action_mode="fixed")
    assert out["frame"].shape == (1, 2, 3, 32, 32)


def test_acpnet_joins_the_action_with_the_image_at_the_content_input():
    """The ACVG paper (line 185): ACPNet augments the image x_t with the action. The first content conv sees
    [x_t, a_t tiled] (3 + m channels), nothing joins a_t at the bottleneck, and the motion path is action-free."""
    wm = build_world_model("acpnet", image_size=32, **TINY).eval()
    gen = wm.generator
    assert gen.action_join == "input" and gen.action_path == "content"
    assert gen.content.stages[0][0].in_channels == 3 + 2
    assert gen.motion["velocity"].encoder.stages[0][0].in_channels == 3
    assert gen.combination.net[0][0].in_channels == 16 + 16  # content bottleneck + ConvLSTM, no action maps
    # The action reaches the prediction: a changed a_t changes x~_{t+1} from one step on.
    frame, flow = torch.rand(2, 3, 32, 32) * 2 - 1, torch.zeros(2, 3, 32, 32)
    state = gen.init_state(2)
    a = gen.step(frame, flow, torch.zeros(2, 2), state)[0]
    b = gen.step(frame, flow, torch.full((2, 2), 1.5), state)[0]
    assert (a - b).abs().amax(dim=(1, 2, 3)).min() > 1e-6


def test_conv_lstm_resume_and_td_module():
    lstm = ConvLSTM(5, hidden_channels=[6, 7], num_layers=2, kernel_size=3, activation="tanh")
    xs = torch.randn(4, 1, 5, 8, 8)
    state = lstm.init_state(1, 8, 8)
    outs = []
    for x in xs:
        out, *state = lstm(x, *state)
        outs.append(out)
    # Resume from a saved state: run 2 steps, keep the state in a tensordict, run the other 2 from it.
    module = lstm.td_module(in_key="x", out_key="h", state_key="s")
    td = TensorDict({"s": dict(zip(lstm.state_names, lstm.init_state(1, 8, 8)))}, [1])
    for t, x in enumerate(xs):
        td["x"] = x
        module(td)
        td["s"] = td["next", "s"]
        torch.testing.assert_close(td["h"], outs[t])
    assert outs[-1].shape == (1, 7, 8, 8)


@pytest.mark.parametrize("bound", [None, 2.2])
def test_actor(bound):
    actor = Actor(action_dim=2, latent_shape=(16, 4, 4), action_bound=bound).eval()
    assert actor.hidden == 2  # the official LSTMCell has a_dim units
    h, c = actor.init_state(3)
    a, (h, c) = actor.step(torch.randn(3, 2), torch.randn(3, 16, 4, 4) * 100, (h, c))
    assert a.shape == (3, 2) and h.shape == (3, 2)
    if bound is not None:
        assert a.abs().max() <= bound
    td = TensorDict({"action": torch.randn(3, 2), "next": {"latent": torch.randn(3, 16, 4, 4)},
                     "actor": {"h": h, "c": c}}, [3])
    actor.td_module()(td)
    assert td["next", "action_pred"].shape == (3, 2)


def test_autoregressive_actor_adds_its_change_to_the_linear_prediction_from_its_history():
    torch.manual_seed(0)
    k, m = 3, 2
    actor = Actor(action_dim=m, latent_shape=(16, 4, 4), residual=True, autoregression=k).eval()
    assert actor.state_names == ("h", "c", "history")
    latent = torch.randn(4, 16, 4, 4)
    state = actor.init_state(4)
    past = torch.randn(4, 3, m)
    for t in range(2):
        state = actor.observe(past[:, t], state)
    a, state = actor.step(past[:, 2], latent, state)
    torch.testing.assert_close(state[2], past.reshape(4, k * m))  # the last k actions, oldest first
    torch.testing.assert_close(a, past[:, 2])  # untrained: head zero, W holds a_t
    weight, bias = torch.randn(m, k * m), torch.randn(m)
    actor.set_autoregression(weight, bias)
    a, _ = actor.step(past[:, 2], latent, state)
    history = torch.cat([past[:, 1:].reshape(4, -1), past[:, 2]], 1)  # shifted by one: a_t appended again
    torch.testing.assert_close(a, history @ weight.t() + bias)
    with torch.no_grad():  # a trained head adds its change on top of the prior
        actor.mlp[-1].bias.fill_(0.5)
    a2, _ = actor.step(past[:, 2], latent, state)
    torch.testing.assert_close(a2, a + 0.5)
    with pytest.raises(ValueError, match="weight"):
        actor.set_autoregression(torch.randn(m, m), bias)
    with pytest.raises(ValueError, match="residual"):
        Actor(action_dim=m, latent_shape=(16, 4, 4), autoregression=k)


@pytest.mark.parametrize("size", [64, 128])
def test_discriminator(size):
    disc = build_discriminator(image_size=size, num_frames=4, widths=(4, 8, 4, 4))
    frames = torch.rand(2, 4, 3, size, size) * 2 - 1
    logits = disc(frames)
    assert logits.shape == (2,)
    td = TensorDict({"frame": frames}, [2])
    assert disc.td_module()(td)["logit"].shape == (2,)
    with pytest.raises(ValueError, match="expected frames"):
        disc(frames[:, :3])


def test_parameter_free_references():
    ctx = make_context(2, 3, 32)
    copy = build_world_model("copy_last", image_size=32).rollout(ctx, horizon=3)
    last = ctx["frame"][:, -1:]
    torch.testing.assert_close(copy["frame"], last.expand(-1, 3, -1, -1, -1))
    lin = build_world_model("linear", image_size=32).rollout(ctx, horizon=3)
    o = ctx["flow"][:, -1]
    x1 = (ctx["frame"][:, -1] + o).clamp(-1, 1)
    torch.testing.assert_close(lin["frame"][:, 0], x1)
    torch.testing.assert_close(lin["frame"][:, 1], (x1 + (x1 - ctx["frame"][:, -1])).clamp(-1, 1))


def test_registry_errors_and_kwargs():
    with pytest.raises(ValueError, match="unknown model"):
        build_world_model("nope")
    with pytest.raises(TypeError, match="unknown world-model kwargs"):
        build_world_model("acvg", image_size=32, width=3)
    with pytest.raises(ValueError, match="multiple of"):
        build_world_model("mcnet", image_size=36, **TINY)
    wm = build_world_model("acvg", image_size=32, convlstm_channels=12, convlstm_layers=2, actor_hidden=5,
                           actor_norm="none", convlstm_activation="tanh", **TINY)
    assert wm.generator.motion["velocity"].lstm.hidden_channels == (12, 12)
    assert wm.actor.hidden == 5
    # VANet has a second (acceleration) motion path and keeps o_{t-1} in its state.
    vanet = build_world_model("vanet", image_size=32, **TINY)
    assert set(vanet.generator.motion) == {"velocity", "acceleration"}
    assert vanet.generator.state_names[-1] == "prev_flow"


def test_kaiming_init_keeps_the_activation_scale_and_leaves_the_head_and_gates_alone():
    """conv_init="kaiming": He-uniform with LeakyReLU(0.2)'s gain on every hidden conv. Glorot-uniform (the
    official initializer) halves the variance at every leaky layer of a stage with fan_in ~ fan_out; He keeps
    it. The decoder's zero head (copy-last start) and the ConvLSTM's gate convolutions are not touched."""
    kw = dict(widths=(8, 16, 32), encoder_kernels=(3, 3, 3), activation="leaky_relu", output_mode="warp",
              convlstm_activation="tanh")
    torch.manual_seed(0)
    xavier = Generator(64, 2, **kw)
    torch.manual_seed(0)
    kaiming = Generator(64, 2, conv_init="kaiming", **kw)
    x = torch.rand(16, 3, 64, 64) * 2 - 1
    with torch.no_grad():
        std_x = xavier.content(x)[0].std().item()
        std_k = kaiming.content(x)[0].std().item()
    assert std_k > 3 * std_x and 0.3 < std_k < 3.0, (std_x, std_k)
    conv = kaiming.content.stages[1][0]
    bound = (6 / ((1 + 0.2 ** 2) * conv.weight[0].numel())) ** 0.5  # He-uniform's bound for LeakyReLU(0.2)
    assert conv.weight.abs().max() <= bound and conv.weight.abs().max() > 0.9 * bound
    assert torch.equal(kaiming.decoder.head.weight, torch.zeros_like(kaiming.decoder.head.weight))
    for (name, p_x), p_k in zip(xavier.motion.named_parameters(), kaiming.motion.parameters()):
        if name.startswith("lstm"):
            assert torch.equal(p_x, p_k), name
    with pytest.raises(ValueError, match="conv_init"):
        Generator(64, 2, conv_init="orthogonal", **kw)


@pytest.mark.parametrize("name", ["acvg", "vanet"])
def test_residual_output_starts_as_copy_last_and_learns_the_change(name):
    """output_mode="residual" (x_t + F, the paper's eq. 3): untrained, it predicts the last frame; its
    gradient reaches the last layer so training moves it off copy-last."""
    ctx = make_context(2, 3, 32)
    wm = build_world_model(name, image_size=32, output_mode="residual", **TINY)
    pred = wm.rollout(ctx, horizon=3, action_mode="fixed")
    copy = build_world_model("copy_last", image_size=32).rollout(ctx, horizon=3)
    torch.testing.assert_close(pred["frame"], copy["frame"])
    target = torch.rand_like(pred["frame"]) * 2 - 1
    (pred["frame"] - target).abs().mean().backward()
    assert wm.generator.decoder.head.weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="output_mode"):
        build_world_model(name, image_size=32, output_mode="sigmoid", **TINY)


def test_residual_actor_starts_by_holding_the_last_action():
    ctx = make_context(2, 3, 32)
    wm = build_world_model("acvg", image_size=32, actor_residual=True, **TINY).eval()
    pred = wm.rollout(ctx, horizon=4, action_mode="closed_loop")
    torch.testing.assert_close(pred["action"], ctx["action"][:, -1:].expand(-1, 4, -1))
    (pred["action"] - 1).pow(2).mean().backward()
    assert wm.actor.mlp[-1].weight.grad.abs().sum() > 0


@pytest.mark.parametrize("action_head", [False, True])
def test_action_standardize_feeds_the_standardized_action(action_head):
    torch.manual_seed(0)
    plain = Generator(image_size=32, output_mode="warp", action_head=action_head, **TINY)
    standard = Generator(image_size=32, output_mode="warp", action_head=action_head, action_standardize=True, **TINY)
    for p in plain.decoder.head.parameters():  # the head starts at zero: give it something to show
        torch.nn.init.normal_(p, std=0.1)
    standard.load_state_dict({**plain.state_dict(), "action_mean": torch.zeros(2), "action_std": torch.ones(2)})
    frame, flow = torch.rand(2, 3, 32, 32) * 2 - 1, torch.rand(2, 3, 32, 32) * 0.1
    action = torch.tensor([[0.6, -0.2], [0.9, 0.3]])
    # until the statistics are set it is the identity
    torch.testing.assert_close(standard.step(frame, flow, action, standard.init_state(2))[0],
                               plain.step(frame, flow, action, plain.init_state(2))[0])
    mean, std = torch.tensor([0.6, 0.0]), torch.tensor([0.2, 0.1])
    standard.set_action_statistics(mean, std)
    got = standard.step(frame, flow, action, standard.observe(frame, flow, action, standard.init_state(2)))[0]
    z = (action - mean) / std
    want = plain.step(frame, flow, z, plain.observe(frame, flow, z, plain.init_state(2)))[0]
    torch.testing.assert_close(got, want)
    assert not torch.allclose(got, plain.step(frame, flow, action, plain.init_state(2))[0])
    assert torch.equal(standard.state_dict()["action_std"], std)  # saved with the weights
    with pytest.raises(ValueError, match="std > 0"):
        standard.set_action_statistics(mean, torch.tensor([0.2, 0.0]))
    # action-free generators have nothing to standardize
    assert not Generator(image_size=32, action_path="none", action_standardize=True, **TINY).action_standardize


def test_standardized_actor_reads_and_changes_actions_in_units_of_the_training_std():
    torch.manual_seed(0)
    plain = Actor(action_dim=2, latent_shape=(16, 4, 4), residual=True, dropout=0.0)
    standard = Actor(action_dim=2, latent_shape=(16, 4, 4), residual=True, dropout=0.0, standardize=True)
    torch.nn.init.normal_(plain.mlp[-1].weight, std=0.1)  # the residual head starts at zero
    standard.load_state_dict({**plain.state_dict(), "action_mean": torch.zeros(2), "action_std": torch.ones(2)})
    mean, std = torch.tensor([0.6, 0.0]), torch.tensor([0.2, 0.5])
    standard.set_action_statistics(mean, std)
    action, latent = torch.tensor([[0.7, -0.2], [0.4, 0.3]]), torch.randn(2, 16, 4, 4)
    got, (h, _) = standard.step(action, latent, standard.init_state(2))
    z = (action - mean) / std
    change, (h_want, _) = plain.step(z, latent, plain.init_state(2))
    torch.testing.assert_close(h, h_want)  # the LSTM saw the standardized action
    torch.testing.assert_close(got, action + std * (change - z))  # a_t + std * head
    assert torch.equal(standard.state_dict()["action_mean"], mean)
    with pytest.raises(ValueError, match="std > 0"):
        standard.set_action_statistics(mean, torch.tensor([0.2, 0.0]))
    untrained = Actor(action_dim=2, latent_shape=(16, 4, 4), residual=True, standardize=True).eval()
    untrained.set_action_statistics(mean, std)
    torch.testing.assert_close(untrained.step(action, latent, untrained.init_state(2))[0], action)  # holds a_t


def test_warp_interpolation_moves_by_whole_pixels_exactly_and_bicubic_keeps_more_detail():
    """warp(image, d): a whole-pixel shift is exact in both modes; ten half-pixel shifts back and forth
    (what an imagined rollout does to a frame it resamples every step) low-pass a bilinear image far more
    than a bicubic one."""
    from acvg_rl.models.blocks import warp

    torch.manual_seed(0)
    image = torch.rand(1, 3, 16, 16) * 2 - 1
    shift = torch.zeros(1, 2, 16, 16)
    shift[:, 0] = 1.0  # out[p] = image[p + (1, 0)]: one pixel to the left, border repeated
    for mode in ("bilinear", "bicubic"):
        out = warp(image, shift, mode)
        torch.testing.assert_close(out[..., :-1], image[..., 1:], atol=1e-5, rtol=0)
        torch.testing.assert_close(out[..., -1], image[..., -1], atol=1e-5, rtol=0)

    def detail(mode: str) -> float:
        x = image
        for k in range(10):
            x = warp(x, shift * (0.5 if k % 2 == 0 else -0.5), mode)
        inner = x[..., 2:-2, 2:-2]  # away from the border padding
        return (inner[..., 1:] - inner[..., :-1]).abs().mean().item()

    original = (image[..., 2:-2, 3:-2] - image[..., 2:-2, 2:-3]).abs().mean().item()
    assert detail("bilinear") < 0.6 * original
    assert detail("bicubic") > detail("bilinear") * 1.3
    gen = Generator(image_size=32, output_mode="warp", warp_interpolation="bicubic", **TINY)
    assert gen.decoder.interpolation == "bicubic"
    with pytest.raises(ValueError, match="warp interpolation"):
        Generator(image_size=32, output_mode="warp", warp_interpolation="nearest", **TINY)


def _constant_displacement_world_model(compose: bool, dx: float):
    """An ACVG world model whose warp head outputs d = (dx, 0) and r = 0 everywhere, whatever it sees."""
    wm = build_world_model("acvg_fa", image_size=32, output_mode="warp", warp_compose=compose, **TINY)
    with torch.no_grad():
        wm.generator.decoder.head.weight.zero_()
        wm.generator.decoder.head.bias.zero_()
        wm.generator.decoder.head.bias[0] = dx
    return wm.eval()


def test_composed_warp_samples_the_last_real_frame_once():
    """Ten imagined steps of a half-pixel shift: composed, the prediction is the last real frame moved by
    exactly 5 pixels; warping every prediction again (the default) blurs it. The first step, from a real
    frame, is the plain warp output in both."""
    torch.manual_seed(0)
    ctx = make_context(2, 3, 32)
    last = ctx["frame"][:, -1]
    composed = _constant_displacement_world_model(True, 0.5).rollout(ctx, horizon=10, action_mode="fixed")["frame"]
    per_step = _constant_displacement_world_model(False, 0.5).rollout(ctx, horizon=10, action_mode="fixed")["frame"]
    torch.testing.assert_close(composed[:, 0], per_step[:, 0])
    shifted = last[..., 5:-6]  # out[p] = last[p + 5]: away from the border padding
    torch.testing.assert_close(composed[:, 9, ..., :-11], shifted, atol=1e-4, rtol=0)
    assert (per_step[:, 9, ..., :-11] - shifted).abs().mean() > 0.05
    gen = build_world_model("acvg", image_size=32, output_mode="warp", warp_compose=True, **TINY).generator
    assert gen.state_names[-4:] == ("warp_anchor", "warp_displacement", "warp_correction", "warp_output")
    with pytest.raises(ValueError, match="warp_compose needs output_mode='warp'"):
        build_world_model("acvg", image_size=32, output_mode="residual", warp_compose=True, **TINY)


def test_composed_warp_restarts_from_a_frame_that_is_not_its_own_prediction():
    """Fed a real frame mid-rollout (a user's stepwise API call), the composed model predicts what the
    per-step model predicts from it: the composition starts again from that frame. Gradients reach the head."""
    torch.manual_seed(0)
    ctx = make_context(2, 3, 32)
    models = {c: _constant_displacement_world_model(c, 0.3) for c in (True, False)}
    for wm in models.values():
        wm.generator.decoder.head.weight.data.normal_(0, 0.05)
    models[False].load_state_dict(models[True].state_dict())
    states = {c: wm.init_state(ctx) for c, wm in models.items()}
    for c, wm in models.items():
        states[c], _ = wm.step(states[c])  # imagined: composed and per-step now differ in interpolation only
    real = torch.rand(2, 3, 32, 32) * 2 - 1
    out = {}
    for c, wm in models.items():
        state = states[c].clone()
        state.set("flow", real - ctx["frame"][:, -1])  # the same flow for both
        state.set("frame", real)
        out[c] = wm.step(state)[1]["frame"]
    torch.testing.assert_close(out[True], out[False])
    pred = models[True].rollout(ctx, horizon=4, action_mode="fixed")["frame"]
    pred.abs().mean().backward()
    assert models[True].generator.decoder.head.weight.grad.abs().sum() > 0
