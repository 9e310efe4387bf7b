"""A trained run as a TorchRL world model: loaded frozen with its action convention, imagination without
autograd unless asked, contexts and goals from the replay buffer through collectors and batched envs, partial
resets, planners at any batch, MPC as a policy with its history in the tensordict, the real env in the model's
convention (embedded and RoAM normalizers), rewards by hand, and torchrl's world-model API."""

import math

import gymnasium as gym
import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.envs import GymWrapper, SerialEnv, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

import acvg_rl
from acvg_rl.agents import make_policy
from acvg_rl.control import ActorPrior, ForwardSpeedReward, GoalViewReward, MPCPolicy, make_goal_env, make_planner
from acvg_rl.data import load_storage, make_replay_buffer, read_metadata
from acvg_rl.world_model import (ActionConvention, ContextSampler, ImaginationEnv, build_world_model,
                                 make_model_env)
from acvg_rl.world_model.torchrl_api import world_model_env

DEBUG_MODEL = {"widths": (8, 8, 16), "convlstm_channels": 16, "output_mode": "residual"}


@pytest.fixture(scope="module")
def run(debug_run_folder):
    return debug_run_folder / "runs" / "acvg"


@pytest.fixture(scope="module")
def model(run):
    return acvg_rl.load_world_model(run)


@pytest.fixture(scope="module")
def buffer(run):
    return make_replay_buffer(acvg_rl.run_dataset(run), "train", batch_size=1, slice_len=9)


def test_loaded_run_is_frozen_in_eval_mode_with_the_training_convention(run, model):
    assert not model.training and not any(p.requires_grad for p in model.parameters())
    dataset = acvg_rl.run_dataset(run)
    actions = load_storage(dataset, "train").get(slice(None)).get("action")
    c = model.action_convention
    assert c.normalizers == pytest.approx(read_metadata(dataset)["action_normalizers"])
    assert c.low == pytest.approx(actions.min(0).values.tolist()) and c.high == pytest.approx(actions.max(0).values.tolist())
    space = ImaginationEnv(model).action_spec.space  # the env's default spec: the training range
    torch.testing.assert_close(space.low, torch.tensor(c.low))
    torch.testing.assert_close(space.high, torch.tensor(c.high))


def test_loaded_channels_last_imagines_what_the_nchw_model_does(run, model, buffer):
    assert model.generator.decoder.head.weight.is_contiguous(memory_format=torch.channels_last)
    nchw = acvg_rl.load_world_model(run, channels_last=False)
    assert nchw.generator.decoder.head.weight.is_contiguous()
    contexts = ContextSampler(buffer, context=3, goal_offset=(2, 4))
    actions = torch.linspace(-1, 1, 8).reshape(4, 1, 2).expand(4, 2, 2).contiguous()
    frames = []
    for m in (model, nchw):
        torch.manual_seed(0)
        env = ImaginationEnv(m, context_source=contexts, batch_size=[2])
        td = env.reset()
        for a in actions:
            td = env.step(td.set("action", env.action_spec.project(a)))["next"]
        frames.append(td["frame"])
    torch.testing.assert_close(frames[0], frames[1], atol=1e-4, rtol=1e-4)
    assert frames[0].std() > 0.05  # imagined pictures, not a constant


def test_imagination_builds_no_graph_unless_differentiable(model, buffer):
    contexts = ContextSampler(buffer, context=3, goal_offset=(2, 4))
    reward = [GoalViewReward(), ForwardSpeedReward()]
    env = ImaginationEnv(model, context_source=contexts, batch_size=[2], reward=reward)
    policy = make_policy(model.image_size, env.action_spec)
    out = env.rollout(3, policy)
    assert not out["next", "frame"].requires_grad and not out["next", "reward"].requires_grad
    diff = ImaginationEnv(model, context_source=contexts, batch_size=[2], reward=reward, differentiable=True)
    out = diff.rollout(3, policy)
    out["next", "reward"].sum().backward()
    grads = [p.grad for p in policy.parameters()]
    assert all(g is not None for g in grads) and sum(g.abs().sum() for g in grads) > 0
    assert all(p.grad is None for p in model.parameters())  # the model stays frozen


def test_collector_over_a_transformed_env_draws_new_windows_at_every_reset(model, buffer):
    torch.manual_seed(1)
    env = TransformedEnv(ImaginationEnv(model, context_source=buffer, batch_size=[2], reward=ForwardSpeedReward()),
                         StepCounter(max_steps=3))
    collector = Collector(env, None, frames_per_batch=18, total_frames=36)
    starts = []
    for batch in collector:
        assert not batch["frame"].requires_grad and not batch["next", "frame"].requires_grad
        first = batch["step_count"][..., 0] == 0
        starts.append(batch["frame"][first])
    collector.shutdown()
    starts = torch.cat(starts)  # 2 envs x 3 episodes x 2 batches
    assert len(starts) == 12
    distinct = {tuple(s.flatten()[:64].round(decimals=4).tolist()) for s in starts}
    assert len(distinct) >= 10  # windows drawn anew (a few may repeat by chance in a small dataset)


def test_partial_reset_draws_only_for_the_elements_reset(model, buffer):
    env = ImaginationEnv(model, context_source=buffer, batch_size=[3])
    td = env.reset()
    td = env.step_mdp(env.rand_step(td))
    before = td.clone()
    td.set("_reset", torch.tensor([[False], [True], [False]]))
    after = env.reset(td)
    for i in (0, 2):
        torch.testing.assert_close(after["frame"][i], before["frame"][i])
        torch.testing.assert_close(after["generator"][i], before["generator"][i])
    assert not torch.equal(after["frame"][1], before["frame"][1])


@pytest.mark.parametrize("batch_size", [[], [3]])
def test_specs_hold_at_every_batch_setting_and_planners_plan_for_it(model, buffer, batch_size):
    contexts = ContextSampler(buffer, context=3, goal_offset=(2, 4))
    env = ImaginationEnv(model, context_source=contexts, batch_size=batch_size,
                         reward=[GoalViewReward(), ForwardSpeedReward()])
    check_env_specs(env)
    for kind in ("cem", "mppi"):
        planner = make_planner(kind, env, horizon=2, candidates=4, top_k=2, optim_steps=1)
        action = planner(env.reset())["action"]
        assert action.shape == (*batch_size, 2)
        assert env.action_spec.is_in(action)


def test_serial_env_of_imagination_passes_check_env_specs(model, buffer):
    check_env_specs(SerialEnv(2, lambda: ImaginationEnv(model, context_source=buffer)))


def test_reset_refuses_a_context_source_batch_that_is_not_asked_for(model):
    env = ImaginationEnv(model, context_source=lambda n: TensorDict(
        {"frame": torch.zeros(n + 1, 3, 3, 32, 32), "flow": torch.zeros(n + 1, 3, 3, 32, 32),
         "action": torch.zeros(n + 1, 3, 2)}, [n + 1, 3]))
    with pytest.raises(ValueError, match="context source gave a batch"):
        env.reset()


def test_actor_prior_with_a_zero_correction_is_the_actors_closed_loop(model, buffer):
    base = ImaginationEnv(model, context_source=buffer)
    env = TransformedEnv(base, ActorPrior())
    td = env.reset()
    stepped = env.step(td.clone().set("action", torch.zeros(2)))
    own = base.step(td.clone().set("action", base.action_spec.project(td["action_pred"])))
    torch.testing.assert_close(stepped["next", "frame"], own["next", "frame"])
    width = base.action_spec.space.high - base.action_spec.space.low
    torch.testing.assert_close(env.action_spec.space.high, width)


def test_mpc_with_the_actor_prior_and_no_search_acts_with_the_actors_own_prediction(model):
    real = make_model_env(make_goal_env(model.image_size, max_steps=3), model)
    alone = MPCPolicy(model, "cem", context=3, horizon=2, candidates=4, top_k=2, optim_steps=0, prior="actor")
    real.append_transform(alone.primer())
    out = real.rollout(3, alone)
    x0 = out["frame"][0]
    histories = [(x0.expand(3, *x0.shape), torch.zeros(2, 2))]  # the first decision: the first frame, at rest
    histories += [(out["mpc", "frames"][t], out["mpc", "actions"][t]) for t in (1, 2)]
    for t, (frames, actions) in enumerate(histories):  # the actor's a~_t, warmed up on the real frames before x_t
        state = alone._state(frames, actions, out["frame"][t], out["goal"][t])
        expected = alone.action_spec.project(state["action_pred"])
        torch.testing.assert_close(out["action"][t], expected)
    assert out["action"].std(0).abs().sum() > 0  # it follows what the frames show, not one fixed action
    with pytest.raises(ValueError, match="optim_steps must be >= 1, or 0 with prior='actor'"):
        MPCPolicy(model, "cem", optim_steps=0)


def test_mpc_policy_carries_its_history_and_collector_resets_clear_it(model):
    real = make_model_env(make_goal_env(model.image_size, max_steps=3), model)
    mpc = MPCPolicy(model, "cem", context=3, horizon=2, candidates=4, top_k=2, optim_steps=1)
    real.append_transform(mpc.primer())
    out = real.rollout(3, mpc)
    frames = out["frame"]
    history = out["next", "mpc"][-1]  # after the third step: frames x_0..x_2, actions a_1, a_2
    torch.testing.assert_close(history["frames"], frames[-3:])
    torch.testing.assert_close(history["actions"], out["action"][-2:])
    assert history["steps"].item() == 3
    # the root holds what each decision read: nothing yet at the first, then the history after the step before
    assert out["mpc", "steps"].flatten().tolist() == [0, 1, 2]
    torch.testing.assert_close(out["mpc"][1:].to_tensordict(), out["next", "mpc"][:-1].to_tensordict())
    collector = Collector(real, mpc, frames_per_batch=7, total_frames=7)
    batch = next(iter(collector))
    collector.shutdown()
    steps = batch["next", "mpc", "steps"].flatten().tolist()  # written after each step: 1, 2, 3 then a new episode
    assert steps[:4] == [1, 2, 3, 1]
    assert batch["mpc", "steps"].flatten().tolist()[:4] == [0, 1, 2, 0]  # the reset clears it
    low, high = mpc.action_spec.space.low, mpc.action_spec.space.high
    assert ((batch["action"] >= low - 1e-6) & (batch["action"] <= high + 1e-6)).all()


def test_mpc_carried_warm_up_is_the_last_decisions_state_stepped_by_the_action_taken(model):
    real = make_model_env(make_goal_env(model.image_size, max_steps=4), model)
    mpc = MPCPolicy(model, "cem", context=3, horizon=2, candidates=4, top_k=2, optim_steps=1, warm_start="carry")
    real.append_transform(mpc.primer())
    torch.manual_seed(0)
    out = real.rollout(3, mpc)
    carried = out["next", "mpc", "state"]
    # step 0 warms up as "window" does; step t advances step t-1's state by a_(t-1), then sees the real x_t
    window = MPCPolicy(model, "cem", context=3, horizon=2, candidates=4, top_k=2, optim_steps=1)
    first = window._state(out["mpc", "frames"][0], out["mpc", "actions"][0], out["frame"][0], out["goal"][0])
    torch.testing.assert_close(carried[0]["generator"].to_tensordict(), first["generator"].to_tensordict())
    for t in (1, 2):
        stepped = mpc.model.step_module().transition(carried[t - 1].to_tensordict(), out["action"][t - 1])
        torch.testing.assert_close(carried[t]["generator"].to_tensordict(), stepped["generator"].to_tensordict())
        torch.testing.assert_close(carried[t]["frame"], out["frame"][t])
    # a new episode in the batch starts from its own window warm-up, not the last episode's state
    collector = Collector(real, mpc, frames_per_batch=6, total_frames=6)
    batch = next(iter(collector))
    collector.shutdown()
    assert batch["mpc", "steps"].flatten().tolist() == [0, 1, 2, 3, 0, 1]
    x = batch["frame"][4]  # the new episode's first frame: its history is that frame, at rest
    fresh = window._state(x.expand(3, *x.shape), torch.zeros(2, 2), x, batch["goal"][4])
    torch.testing.assert_close(batch["next", "mpc", "state"][4]["generator"].to_tensordict(),
                               fresh["generator"].to_tensordict())
    with pytest.raises(ValueError, match="warm_start"):
        MPCPolicy(model, warm_start="every")


class _RecordingCamera(gym.Env):
    """A picture env that records the raw actions it is given."""

    def __init__(self, size: int = 40) -> None:
        self.observation_space = gym.spaces.Dict({"frame": gym.spaces.Box(0, 255, (size, size, 3), np.uint8)})
        self.action_space = gym.spaces.Box(np.array([-0.22, -2.84], np.float32), np.array([0.22, 2.84], np.float32))
        self.received, self.size = [], size

    def _obs(self):
        return {"frame": np.full((self.size, self.size, 3), 51 * (len(self.received) % 5), np.uint8)}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.received = []
        return self._obs(), {}

    def step(self, action):
        self.received.append(np.asarray(action, dtype=np.float64))
        return self._obs(), 0.0, False, False, {}


@pytest.mark.parametrize("normalizers", [(0.22, 2.84), (0.1, 1.8)])  # the embedded world's and RoAM's
def test_the_real_env_speaks_the_models_convention(normalizers):
    torch.manual_seed(0)
    model = build_world_model("acvg", 32, 2, **DEBUG_MODEL).eval().requires_grad_(False)
    model.action_convention = ActionConvention(normalizers, (0.0, -0.5), (1.0, 0.5))
    camera = _RecordingCamera()
    env = make_model_env(GymWrapper(camera), model)
    check_env_specs(env)
    td = env.reset()
    assert td["frame"].shape == (3, 32, 32) and td["frame"].min() >= -1 and td["frame"].max() <= 1
    assert (td["flow"] == 0).all()
    action = torch.tensor([0.5, -0.25])
    td = env.step(td.set("action", action))
    np.testing.assert_allclose(camera.received[-1], (0.5 * normalizers[0], -0.25 * normalizers[1]), rtol=1e-6)
    # the frame went from 0 to 51 (of 255): -1 -> 2 * 0.2 - 1, and the flow says so
    torch.testing.assert_close(td["next", "flow"], torch.full((3, 32, 32), 0.4), atol=1e-5, rtol=0)
    # the spec is the env's own range in normalized units
    torch.testing.assert_close(env.action_spec.space.high, torch.tensor([0.22 / normalizers[0], 2.84 / normalizers[1]]))
    # a policy trained in imagination acts here unchanged
    imagination = ImaginationEnv(model, TensorDict({"frame": torch.zeros(3, 3, 32, 32), "flow": torch.zeros(3, 3, 32, 32),
                                                    "action": torch.zeros(3, 2)}, [3]))
    policy = make_policy(32, imagination.action_spec, keys=("frame", "flow"))
    imagination.rollout(2, policy)
    with torch.no_grad():
        env.rollout(2, policy)


def test_goal_view_reward_against_hand_computed_values():
    goal = torch.full((3, 8, 8), -0.2)
    goal[:, :4] = 0.6  # upper half "walls"; the floor window (lower 2 rows, central 4 columns) is -0.2
    current = goal.clone()
    current[:, 6:] = 0.2  # the current frame's floor window differs by 0.4 per channel
    reward = GoalViewReward(clearance_weight=1.0, goal_weight=0.5, pool=2, floor_rows=0.25, floor_cols=0.5)
    # a uniform goal window: the minimum spread 0.05; |x - mu|^2 = 3 * 0.4^2 = 0.48 over 2 sigma^2: exp(-96)
    assert reward.clearance(goal, goal).item() == pytest.approx(1.0)
    assert reward.clearance(current, goal).item() == pytest.approx(math.exp(-96), abs=1e-30)
    # pooled 2x2: only the bottom cells differ, by 0.4 * (2 / 4) rows = 0.2; d = 2 cells of 4 * 0.04 / 4
    assert reward.distance(current, goal).item() == pytest.approx(0.02)
    half = (goal + current) / 2  # d = 0.005: log-progress from `current` is log(0.02 / 0.005)
    td = TensorDict({"frame": current[None], "goal": goal[None], ("next", "frame"): half[None]}, [1])
    expected = math.exp(-24) + 0.5 * math.log(4)
    assert reward(td)["reward"].item() == pytest.approx(expected, abs=1e-6)
    speed = ForwardSpeedReward(weight=0.5, scale=2.0)
    assert speed(TensorDict({"action": torch.tensor([[1.0, 3.0]])}, [1]))["reward"].item() == pytest.approx(0.25)


def test_torchrl_world_model_env_and_its_faults(model, buffer):
    from torchrl.envs.model_based import WorldModelEnv

    world_model = model.as_torchrl_world_model(ForwardSpeedReward())
    reference = ImaginationEnv(model, reward=ForwardSpeedReward())
    with pytest.raises(ValueError, match="expanded shape"):  # torchrl's own spec expansion (docs/torchrl.md)
        WorldModelEnv(world_model, reference)
    env = world_model_env(world_model, reference)
    context = ContextSampler(buffer, context=3)(2).select("context")
    start = world_model.encode(context.clone())
    actions = torch.tensor([[0.5, 0.1], [0.2, -0.1]])
    ours = env.rollout(2, lambda td: td.set("action", actions), tensordict=start, auto_reset=False)
    theirs = reference.rollout(2, lambda td: td.set("action", actions), tensordict=reference.reset(context),
                               auto_reset=False)
    torch.testing.assert_close(ours["next", "frame"], theirs["next", "frame"])
    torch.testing.assert_close(ours["next", "reward"], theirs["next", "reward"])


def test_dreamer_actor_loss_reads_the_literal_state_key(model, buffer):
    """torchrl's DreamerActorLoss selects "state" whatever its keys say: the env takes the context there."""
    from torchrl.modules import ValueOperator
    from torchrl.objectives import DreamerActorLoss

    contexts = ContextSampler(buffer, context=3, goal_offset=(2, 4))
    env = ImaginationEnv(model, context_source=contexts, reward=[GoalViewReward()], differentiable=True)
    policy = make_policy(model.image_size, env.action_spec)
    value = ValueOperator(torch.nn.Linear(2, 1), in_keys=["action_pred"])
    loss = DreamerActorLoss(policy, value, env, imagination_horizon=2)
    loss.set_keys(belief="goal")
    drawn = contexts(2)
    with pytest.raises(KeyError, match="state"):
        loss(drawn)  # the context under its own name: torchrl asks for "state"
    out, imagined = loss(drawn.rename_key_("context", "state"))
    out["loss_actor"].backward()
    # the imagined rollouts start from the given contexts: their first frame is the model's x~_K of them
    start = model.init_state(drawn["state"])
    torch.testing.assert_close(imagined["frame"][:, 0], start["frame"])


def test_seeded_parallel_workers_draw_their_own_windows(run):
    from torchrl.envs import ParallelEnv

    def make():
        model = acvg_rl.load_world_model(run)
        return ImaginationEnv(model, context_source=make_replay_buffer(acvg_rl.run_dataset(run), "train",
                                                                      batch_size=1, slice_len=5))

    env = ParallelEnv(2, make, mp_start_method="fork")
    try:
        env.set_seed(3)
        first = env.reset()["frame"]
        assert not torch.equal(first[0], first[1])  # each worker its own generator
        env.set_seed(3)
        torch.testing.assert_close(env.reset()["frame"], first)  # and seeded
        check_env_specs(env)
    finally:
        env.close()


def test_a_reset_of_no_element_draws_nothing_and_keeps_every_state(model, buffer):
    drawn = []
    sampler = ContextSampler(buffer, context=3)

    def source(n):
        drawn.append(n)
        return sampler(n)

    env = ImaginationEnv(model, context_source=source, batch_size=[2])
    td = env.reset()
    before = td.clone()
    td.set("_reset", torch.zeros(2, 1, dtype=torch.bool))
    after = env.reset(td)
    torch.testing.assert_close(after["frame"], before["frame"])
    assert drawn == [2]  # the first reset only
