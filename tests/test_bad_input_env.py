"""ImaginationEnv on bad actions and contexts: one-line ImaginationInputError naming what is wrong,
never NaN frames or a raw convolution / reshape error from inside the model."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDict

from acvg_rl.world_model import build_world_model
from acvg_rl.world_model import ImaginationEnv
from acvg_rl.world_model.input_checks import ImaginationInputError

TINY = {"widths": (4, 8, 16), "encoder_kernels": (3, 3, 3)}
S, K = 16, 3


def make_context(*batch: int, scale: float = 1.0) -> TensorDict:
    frames = (torch.rand(*batch, K, 3, S, S) * 2 - 1) * scale
    flow = torch.zeros_like(frames)
    flow[..., 1:, :, :, :] = frames[..., 1:, :, :, :] - frames[..., :-1, :, :, :]
    return TensorDict({"frame": frames, "flow": flow, "action": torch.rand(*batch, K, 2) - 0.5}, [*batch, K])


@pytest.fixture(params=["acvg", "mcnet"])
def env(request):
    wm = build_world_model(request.param, image_size=S, **TINY).eval()
    return ImaginationEnv(wm, make_context(2))


def _step(env, action):
    td = env.reset()
    td.set("action", action)
    with torch.no_grad():
        return env.step(td)


def _refused(fn, *match: str) -> str:
    with pytest.raises(ImaginationInputError) as e:
        fn()
    message = str(e.value)
    assert "\n" not in message
    for m in match:
        assert m in message, message
    return message


@pytest.mark.parametrize("action,match", [
    (torch.full((2, 2), 50.0), "outside the action spec"),
    (torch.tensor([[0.0, -2.3], [0.0, 0.0]]), "outside the action spec"),
    (torch.tensor([[float("nan"), 0.0], [0.0, 0.0]]), "NaN or infinite"),
    (torch.tensor([[float("inf"), 0.0], [0.0, 0.0]]), "NaN or infinite"),
    (torch.zeros(2, 3), "action dimension 2"),
    (torch.zeros(2), "[2, 2]"),
    (torch.zeros(2, 1, 2), "[2, 2]"),
    (torch.zeros(2, 2, dtype=torch.int64), "float32"),
    (torch.zeros(2, 2, dtype=torch.float64), "float32"),
])
def test_bad_actions_are_refused(env, action, match):
    _refused(lambda: _step(env, action), "'action'", match)


def test_actions_on_the_spec_bounds_are_accepted(env):
    out = _step(env, torch.tensor([[2.2, -2.2], [0.0, 2.2]]))
    assert torch.isfinite(out["next", "frame"]).all()


@pytest.mark.parametrize("edit,match", [
    (lambda c: c.set("frame", c["frame"] * 127.5 + 127.5), "[-1, 1]"),
    (lambda c: c["frame"].__setitem__((0, 0, 0, 0, 0), float("nan")), "NaN"),
    (lambda c: c["action"].__setitem__((1, 2, 0), float("nan")), "'action'"),
    (lambda c: c["flow"].__setitem__((1, 2, 0, 0, 0), float("inf")), "'flow'"),
    (lambda c: c.set("frame", ((c["frame"] + 1) * 127.5).to(torch.uint8)), "frames_to_float"),
    (lambda c: c.del_("flow"), "no 'flow'"),
])
def test_bad_contexts_are_refused(env, edit, match):
    ctx = make_context(2)
    edit(ctx)
    _refused(lambda: env.reset(TensorDict({"context": ctx}, [2])), "context", match)


def test_a_context_of_the_wrong_size_is_refused():
    wm = build_world_model("acvg", image_size=S, **TINY).eval()
    env = ImaginationEnv(wm, batch_size=[])
    small = TensorDict({"frame": torch.zeros(K, 3, 8, 8), "flow": torch.zeros(K, 3, 8, 8),
                        "action": torch.zeros(K, 2)}, [K])
    _refused(lambda: env.reset(TensorDict({"context": small}, [])), "'frame'", f"[{K}, 3, {S}, {S}]")
    empty = make_context()[:0]
    _refused(lambda: env.reset(TensorDict({"context": empty}, [])), "K = 0")


def test_a_nan_bound_is_refused():
    wm = build_world_model("mcnet", image_size=S, **TINY).eval()
    with pytest.raises(ValueError, match="positive and finite"):
        ImaginationEnv(wm, action_bound=float("nan"))
