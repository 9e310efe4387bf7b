"""MCNet (acvg_rl/models/mcnet.py) against its public code (rubenvillegas/iclr2017mcnet, src/mcnet.py, src/ops.py):
layer shapes and parameter count at gf=64, zero-filled unpooling, the grey difference, the decoder's
relu(unpooled + residual) pattern, causality, no action input, the cpu preset's kwargs, checkpoints."""

from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from tensordict import TensorDict

from acvg_rl.evaluation.loading import load_run_model, save_run_model
from acvg_rl.models.mcnet import MCNet, unpool_zero_filled
from acvg_rl.world_model import build_world_model

ROOT = Path(__file__).resolve().parents[1]
S, K, T = 32, 3, 4


def make_context(batch: int = 2, k: int = K, size: int = S) -> TensorDict:
    frames = torch.rand(batch, k, 3, size, size) * 2 - 1
    flow = torch.zeros_like(frames)
    flow[:, 1:] = frames[:, 1:] - frames[:, :-1]
    return TensorDict({"frame": frames, "flow": flow, "action": torch.randn(batch, k, 2)}, [batch, k])


def tiny() -> MCNet:
    return build_world_model("mcnet", S, 2, widths=(4, 8, 16)).eval().generator


def conv_shapes(module: torch.nn.Module) -> list[tuple[int, int, int]]:
    """(in, out, kernel) of every conv, in registration order."""
    return [(m.in_channels, m.out_channels, m.kernel_size[0]) for m in module.modules()
            if isinstance(m, torch.nn.Conv2d)]


def test_layer_shapes_and_parameter_count_match_the_public_code_at_gf_64():
    gen = build_world_model("mcnet", 64, 2).generator  # defaults: gf = 64, the code's gf_dim
    assert isinstance(gen, MCNet) and gen.gf == 64
    path = gen.motion["difference"]
    # motion_enc: dyn_conv1..3 on the 1-channel grey difference, 5x5 64, 5x5 128, 7x7 256.
    assert conv_shapes(path.encoder) == [(1, 64, 5), (64, 128, 5), (128, 256, 7)]
    # BasicConvLSTMCell([H/8, W/8], [3, 3], 256): one 3x3 conv over [input, h] to the four gates.
    assert path.lstm.hidden_channels == (256,)
    assert conv_shapes(path.lstm) == [(256 + 256, 4 * 256, 3)]
    # content_enc: cont_conv1_1..1_2, 2_1..2_2, 3_1..3_3, all 3x3.
    assert conv_shapes(gen.content) == [(3, 64, 3), (64, 64, 3), (64, 128, 3), (128, 128, 3),
                                        (128, 256, 3), (256, 256, 3), (256, 256, 3)]
    # comb_layers: comb1 (256), comb2 (128), h_comb (256) over [h_dyn, h_cont].
    assert conv_shapes(gen.combination) == [(512, 256, 3), (256, 128, 3), (128, 256, 3)]
    # residual: res{l}_1, res{l}_2 over [motion skip, content skip], the content skip's width.
    assert conv_shapes(gen.fusion) == [(128, 64, 3), (64, 64, 3), (256, 128, 3), (128, 128, 3),
                                       (512, 256, 3), (256, 256, 3)]
    # dec_cnn: deconv3_3, 3_2, 3_1, 2_2, 2_1, 1_2, 1_1 (stride-1 3x3).
    assert conv_shapes(gen.decoder) == [(256, 256, 3), (256, 256, 3), (256, 128, 3), (128, 128, 3), (128, 64, 3),
                                        (64, 64, 3), (64, 3, 3)]
    assert gen.latent_shape == (256, 8, 8)
    # The code's generator variables, counted by hand from its layer list (weights + biases).
    convs = [(1, 64, 5), (64, 128, 5), (128, 256, 7), (512, 1024, 3),                        # motion, LSTM
             (3, 64, 3), (64, 64, 3), (64, 128, 3), (128, 128, 3), (128, 256, 3), (256, 256, 3), (256, 256, 3),
             (512, 256, 3), (256, 128, 3), (128, 256, 3),                                     # comb
             (128, 64, 3), (64, 64, 3), (256, 128, 3), (128, 128, 3), (512, 256, 3), (256, 256, 3),  # residual
             (256, 256, 3), (256, 256, 3), (256, 128, 3), (128, 128, 3), (128, 64, 3), (64, 64, 3), (64, 3, 3)]
    expected = sum(k * k * i * o + o for i, o, k in convs)
    assert sum(p.numel() for p in gen.parameters()) == expected == 14_096_259


def test_zero_filled_unpooling_matches_the_tensorflow_reshape():
    x = torch.arange(2 * 3 * 2 * 3, dtype=torch.float32).reshape(2, 3, 2, 3)  # [B, C, H, W]
    # ops.UnPooling2x2ZeroFilled in NHWC: concat zeros on channels, then on width, reshape to [B, 2H, 2W, C].
    nhwc = x.permute(0, 2, 3, 1).numpy()
    out = np.concatenate([nhwc, np.zeros_like(nhwc)], axis=3)
    out = np.concatenate([out, np.zeros_like(out)], axis=2)
    reference = torch.from_numpy(out.reshape(2, 4, 6, 3)).permute(0, 3, 1, 2)
    torch.testing.assert_close(unpool_zero_filled(x), reference, rtol=0, atol=0)
    assert unpool_zero_filled(x)[0, 1, 2, 4] == x[0, 1, 1, 2]  # x[h, w] lands at (2h, 2w)


def test_motion_input_is_the_grey_difference_in_unit_range():
    gen = tiny()
    flow = torch.zeros(1, 3, S, S)
    flow[:, 0], flow[:, 1], flow[:, 2] = 1.0, -0.5, 0.25
    expected = 0.5 * (0.2989 * 1.0 + 0.5870 * -0.5 + 0.1140 * 0.25)
    d = gen.motion_input(flow)
    assert d.shape == (1, 1, S, S)
    torch.testing.assert_close(d, torch.full_like(d, expected))
    # The difference of the grey frames, as the code computes it (frames in [-1, 1] -> [0, 1]).
    a, b = torch.rand(1, 3, S, S) * 2 - 1, torch.rand(1, 3, S, S) * 2 - 1
    w = torch.tensor([0.2989, 0.5870, 0.1140]).view(1, 3, 1, 1)
    gray = lambda x: ((x + 1) / 2 * w).sum(1, keepdim=True)  # noqa: E731
    torch.testing.assert_close(gen.motion_input(b - a), gray(b) - gray(a))


def test_decoder_adds_the_residual_to_the_unpooled_map_under_a_relu_and_ends_in_tanh():
    gen = tiny()
    seen = {}
    first = gen.decoder.stages[0][0]
    last = gen.decoder.stages[-1][-1]
    hooks = [first.register_forward_hook(lambda m, i, o: seen.__setitem__("first_in", i[0])),
             last.register_forward_hook(lambda m, i, o: seen.__setitem__("last_out", o))]
    h = torch.randn(2, 16, 4, 4)
    res = [torch.randn(2, 4, 32, 32), torch.randn(2, 8, 16, 16), torch.randn(2, 16, 8, 8)]
    try:
        out = gen.decoder(h, res)
    finally:
        for hook in hooks:
            hook.remove()
    torch.testing.assert_close(seen["first_in"], torch.relu(unpool_zero_filled(h) + res[2]))
    torch.testing.assert_close(out, torch.tanh(seen["last_out"]))
    assert out.shape == (2, 3, 32, 32)


def test_cpu_preset_kwargs_build_mcnet_at_gf_8_and_roll_out():
    kwargs = OmegaConf.to_container(OmegaConf.load(ROOT / "configs" / "preset" / "cpu.yaml").model.kwargs)
    wm = build_world_model("mcnet", 64, 2, **kwargs).eval()
    gen = wm.generator
    assert gen.widths == (8, 16, 32) and gen.motion["difference"].lstm.hidden_channels == (kwargs["convlstm_channels"],)
    assert not wm.action_conditioned and not wm.has_actor
    with torch.no_grad():
        out = wm.rollout(make_context(2, 3, 64), horizon=5)
    assert out["frame"].shape == (2, 5, 3, 64, 64) and out["latent"].shape == (2, 5, 32, 8, 8)
    assert out["frame"].abs().max() < 1.0  # tanh, whatever output_mode the preset asks of the other models
    assert set(gen.state_names) == {"difference_h0", "difference_c0"}


def test_causal_one_step_predictions():
    """x~_{t+1} from step t depends on frames and flows up to t only; a change at t changes it."""
    gen, ctx = tiny(), make_context(1, 5)

    def predictions(c):
        state, preds = gen.init_state(1), []
        for t in range(5):
            nxt, _, state = gen.step(c["frame"][:, t], c["flow"][:, t], c["action"][:, t], state)
            preds.append(nxt)
        return torch.stack(preds, 1)

    base = predictions(ctx)
    for t in range(1, 5):
        changed = ctx.clone()
        changed["frame"][:, t:] = torch.rand_like(changed["frame"][:, t:])
        changed["flow"][:, t:] = torch.rand_like(changed["flow"][:, t:])
        out = predictions(changed)
        torch.testing.assert_close(out[:, :t], base[:, :t], rtol=0, atol=0)
        assert not torch.equal(out[:, t], base[:, t])
    # observe() advances the state exactly as step() does.
    state = gen.init_state(1)
    a = gen.observe(ctx["frame"][:, 0], ctx["flow"][:, 1], ctx["action"][:, 0], state)
    b = gen.step(ctx["frame"][:, 0], ctx["flow"][:, 1], ctx["action"][:, 0], state)[2]
    for x, y in zip(a, b):
        torch.testing.assert_close(x, y, rtol=0, atol=0)


def test_actions_change_nothing():
    wm, ctx = build_world_model("mcnet", S, 2, widths=(4, 8, 16)).eval(), make_context()
    base = wm.rollout(ctx, T, "given", future_actions=torch.zeros(2, T, 2))
    other = ctx.clone()
    other["action"] = torch.randn_like(other["action"]) * 5
    again = wm.rollout(other, T, "given", future_actions=torch.randn(2, T, 2) * 5)
    torch.testing.assert_close(again["frame"], base["frame"], rtol=0, atol=0)
    assert sum(p.numel() for p in wm.parameters()) > 0 and not wm.action_conditioned


def test_every_parameter_learns_and_the_td_module_equals_step():
    wm, ctx = build_world_model("mcnet", S, 2, widths=(4, 8, 16)), make_context()
    wm.rollout(ctx, T, "fixed")["frame"].square().mean().backward()
    no_grad = [n for n, p in wm.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert not no_grad
    gen = wm.generator
    state = gen.init_state(2)
    frame, flow, action = ctx["frame"][:, -1], ctx["flow"][:, -1], ctx["action"][:, -1]
    nxt, latent, new_state = gen.step(frame, flow, action, state)
    td = TensorDict({"frame": frame, "flow": flow, "action": action,
                     "generator": dict(zip(gen.state_names, state))}, [2])
    gen.td_module()(td)
    torch.testing.assert_close(td["next", "frame"], nxt)
    torch.testing.assert_close(td["next", "latent"], latent)
    torch.testing.assert_close(td["next", "generator", "difference_c0"], new_state[1])


def test_model_pt_round_trip(tmp_path):
    kwargs = {"widths": [4, 8, 16], "convlstm_channels": 12, "output_mode": "warp", "action_head": True}
    wm = build_world_model("mcnet", S, 2, **kwargs).eval()
    with torch.no_grad():
        for p in wm.parameters():
            p.add_(torch.randn_like(p) * 0.01)  # weights that differ from a fresh build
    path = save_run_model(tmp_path / "model.pt", wm, "mcnet", S, 2, kwargs)
    loaded, record = load_run_model(path)
    assert record["model_name"] == "mcnet" and isinstance(loaded.generator, MCNet)
    ctx = make_context()
    with torch.no_grad():
        torch.testing.assert_close(loaded.rollout(ctx, T)["frame"], wm.rollout(ctx, T)["frame"], rtol=0, atol=0)


def test_bad_image_size_is_refused():
    with pytest.raises(ValueError, match="multiple of 2\\*\\*3 = 8"):
        build_world_model("mcnet", 36, 2, widths=(4, 8, 16))
