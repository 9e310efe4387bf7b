"""The imagination env: specs, equality with ACVGWorldModel.rollout, rewards, TorchRL policies and planners."""

import importlib.util
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torchrl.envs.utils import check_env_specs

from acvg_rl.evaluation.loading import save_run_model
from acvg_rl.world_model import build_world_model
from acvg_rl.world_model import ImaginationEnv, imagined_actor_policy

TINY = {"widths": (4, 8, 16), "encoder_kernels": (3, 3, 3)}
S, K, T = 32, 3, 4
RECIPE = Path(__file__).resolve().parents[1] / "recipes" / "plan_in_imagination.py"


def make_context(*batch: int) -> TensorDict:
    frames = torch.rand(*batch, K, 3, S, S) * 2 - 1
    flow = torch.zeros_like(frames)
    flow[..., 1:, :, :, :] = frames[..., 1:, :, :, :] - frames[..., :-1, :, :, :]
    return TensorDict({"frame": frames, "flow": flow, "action": torch.randn(*batch, K, 2)}, [*batch, K])


class GivenActions:
    """A policy that plays a fixed sequence, one action per call (batch [*, T, m])."""

    def __init__(self, actions: torch.Tensor) -> None:
        self.actions, self.t = actions, 0

    def __call__(self, td):
        td.set("action", self.actions[..., self.t, :])
        self.t += 1
        return td


#: Model variants with extra state: the actor's last k actions, the composed warp's four maps.
VARIANTS = {"acvg_autoregressive_actor": dict(actor_residual=True, actor_autoregression=3),
            "acvg_composed_warp": dict(output_mode="warp", warp_compose=True, action_head=True)}


def build_variant(name: str):
    wm = build_world_model("acvg" if name in VARIANTS else name, image_size=S, **TINY, **VARIANTS.get(name, {}))
    if name == "acvg_composed_warp":  # a head that moves the image, so the composition is exercised
        with torch.no_grad():
            torch.manual_seed(1)
            wm.generator.decoder.head.weight.normal_(0, 0.3)
    return wm.eval()


@pytest.mark.parametrize("name", ["acvg", "vanet", "copy_last", "acvg_autoregressive_actor", "acvg_composed_warp"])
@pytest.mark.parametrize("batch", [(), (2,)])
def test_check_env_specs(name, batch):
    wm = build_variant(name)
    env = ImaginationEnv(wm, make_context(*batch))
    assert env.batch_size == batch
    with torch.no_grad():
        check_env_specs(env)


@pytest.mark.parametrize("name", ["acvg", "acpnet", "linear", "acvg_composed_warp"])
def test_env_rollout_equals_model_rollout(name):
    wm = build_variant(name)
    ctx, future = make_context(2), torch.randn(2, T, 2)
    env = ImaginationEnv(wm, ctx)
    with torch.no_grad():
        ref = wm.rollout(ctx, T, "given", future_actions=future)
        got = env.rollout(T - 1, GivenActions(future))
        frames = torch.cat([got["frame"][:, :1], got["next", "frame"]], dim=1)
        torch.testing.assert_close(frames, ref["frame"])
        torch.testing.assert_close(got["action"], future[:, :T - 1])
        # The model's own closed loop through a TorchRL policy.
        closed = env.rollout(T - 1, imagined_actor_policy(wm))
        ref = wm.rollout(ctx, T, "closed_loop")
        torch.testing.assert_close(torch.cat([closed["frame"][:, :1], closed["next", "frame"]], 1), ref["frame"])


def test_bf16_autocast_env_keeps_its_float32_specs_and_runs_the_model_in_bf16():
    wm = build_variant("acvg")
    ctx, future = make_context(2), torch.randn(2, T, 2).clamp(-2, 2)
    fast = ImaginationEnv(wm, ctx, autocast_dtype=torch.bfloat16)
    with torch.no_grad():
        check_env_specs(fast)
        got = fast.rollout(T - 1, GivenActions(future))
        ref = ImaginationEnv(wm, ctx).rollout(T - 1, GivenActions(future))
    for key in ("frame", ("next", "frame"), ("next", "latent"), ("next", "generator", "velocity_h0")):
        assert got[key].dtype == torch.float32, key
    diff = (got["next", "frame"] - ref["next", "frame"]).abs().max().item()
    assert 0 < diff < 0.1  # bf16 rounding: the model did run in bf16, and stays close to fp32


def test_reward_reset_and_policy_module():
    wm = build_world_model("acvg", image_size=S, **TINY).eval()
    goal = torch.zeros(3, S, S)
    env = ImaginationEnv(wm, reward_fn=lambda f: -(f - goal).square().mean(dim=(-3, -2, -1)), action_bound=2.2)
    with pytest.raises(ValueError, match="no context to reset from"):
        env.reset()
    ctx = make_context(3)
    # A TorchRL policy: a TensorDictModule writing "action" (here a function of the actor's suggestion).
    policy = TensorDictModule(lambda a: 0.5 * a, in_keys=["action_pred"], out_keys=["action"])
    with torch.no_grad():
        td = env.reset(TensorDict({"context": ctx}, [3]))
        assert td.batch_size == (3,)
        out = env.rollout(2, policy, tensordict=td, auto_reset=False)
    assert out.batch_size == (3, 2)
    expected = -(out["next", "frame"] - goal).square().mean(dim=(-3, -2, -1), keepdim=False)
    torch.testing.assert_close(out["next", "reward"][..., 0], expected)
    assert not out["next", "done"].any()
    assert env.action_spec.space.high.max() == pytest.approx(2.2)


def test_default_reward_is_zero():
    wm = build_world_model("mcnet", image_size=S, **TINY).eval()
    env = ImaginationEnv(wm, make_context(2))
    with torch.no_grad():
        out = env.rollout(2)  # random actions from the spec
    assert (out["next", "reward"] == 0).all()


def _load_recipe():
    spec = importlib.util.spec_from_file_location("plan_in_imagination", RECIPE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


TINY_PLAN = ["--image-size", "32", "--widths", "4,8,16", "--candidates", "4", "--top-k", "2", "--horizon", "2",
             "--steps", "2", "--optim-steps", "2", "--context", "3"]


def test_planner_recipe_runs(tmp_path, capsys):
    recipe = _load_recipe()
    result = recipe.main(TINY_PLAN + ["--context-source", "random"])
    assert result["actions"].shape == (2, 2)
    assert result["actions"].abs().max() <= 2.2
    assert result["cost"] >= 0 and result["context"] == "random"
    assert "imagined cost" in capsys.readouterr().out
    # A checkpoint: {"model": state_dict}, loaded with weights_only=True.
    wm = build_world_model("acvg", image_size=32, widths=(4, 8, 16))
    path = tmp_path / "model.pt"
    torch.save({"model": wm.state_dict()}, path)
    again = recipe.main(TINY_PLAN + ["--context-source", "random", "--checkpoint", str(path)])
    assert again["actions"].shape == (2, 2)


def test_planner_recipe_checks_a_runs_model_file(tmp_path):
    recipe = _load_recipe()
    kwargs = {"widths": [4, 8, 16]}
    wm = build_world_model("acvg", 32, 2, **kwargs)
    save_run_model(tmp_path / "model.pt", wm, "acvg", 32, 2, kwargs)
    result = recipe.main(TINY_PLAN + ["--context-source", "random", "--checkpoint", str(tmp_path / "model.pt")])
    assert result["actions"].shape == (2, 2)
    record = torch.load(tmp_path / "model.pt", weights_only=True)
    record["model_kwargs"] = {"widths": [4, 8, 32]}  # weights of another shape than the record describes
    torch.save(record, tmp_path / "bad.pt")
    with pytest.raises(SystemExit) as e:
        recipe.main(TINY_PLAN + ["--context-source", "random", "--checkpoint", str(tmp_path / "bad.pt")])
    assert str(e.value).startswith("error: ") and "bad.pt" in str(e.value) and "\n" not in str(e.value)


def test_planner_recipe_with_simulator():
    pytest.importorskip("acvg_rl.envs.ego_corridor")
    result = _load_recipe().main(TINY_PLAN + ["--context-source", "sim", "--model", "acvg_fa"])
    assert result["context"] == "EgoCorridor" and result["actions"].shape == (2, 2)
