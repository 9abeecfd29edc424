"""FALCON on any Gymnasium environment (issue 13): rewards, spaces, trial caps, generic defaults."""

from __future__ import annotations

import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import flfalcon
from flfalcon.agents import FalconConfig, make_agent
from flfalcon.agents.base import DEFAULT_MAX_TRIAL_STEPS
from flfalcon.agents.baselines import QLearningConfig
from flfalcon.agents.encoding import ObservationEncoder
from flfalcon.agents.falcon import FalconAgent
from flfalcon.agents.presets import GENERIC_DEFAULTS, GENERIC_Q_LEARNING_DEFAULTS, generic_defaults
from flfalcon.agents.rewards import RewardScaler, find_reward_range
from flfalcon.art import FusionART, kernels, norm
from flfalcon.rules import (
    mapped_q_update,
    reward_map,
    scaled_reward,
    td_error_polarity,
    terminal_value,
    unscaled_value,
    widened_map,
)

# ---------------------------------------------------------------- the reward map


def test_reward_map_on_cliffwalking_by_hand():
    # Rewards -1 and -100, γ = 0.9: L = -100, H = 0, a = 0.1 / 100, b = 100 a = 0.1.
    m = reward_map(-100, -1, 0.9)
    assert m.low == -100 and m.high == 0
    assert m.scale == pytest.approx(0.001) and m.offset == pytest.approx(0.1)
    assert scaled_reward(-1, m) == pytest.approx(0.099)
    assert scaled_reward(-100, m) == pytest.approx(0.0)
    # No further reward is worth b / (1 - γ) = 1: the goal is the best place to be.
    assert terminal_value(m, 0.9) == pytest.approx(1.0)


def test_reward_map_on_taxi_by_hand():
    # Rewards -10, -1, +20, γ = 0.5: a = 0.5 / 30, b = 10 a = 1/6, terminal value 1/3.
    m = reward_map(-10, 20, 0.5)
    assert m.scale == pytest.approx(1 / 60) and m.offset == pytest.approx(1 / 6)
    assert scaled_reward(20, m) == pytest.approx(0.5)  # the top: 1 - γ
    assert scaled_reward(-1, m) == pytest.approx(9 / 60)
    assert terminal_value(m, 0.5) == pytest.approx(1 / 3)
    # An episode -1, +20, then nothing: G = -1 + 0.5 * 20 = 9; mapped, 9 / 60 + 0.5 * 0.5 +
    # 0.25 * (1/3) = 0.15 + 0.25 + 1/12 = a G + b / (1 - γ) = 0.15 + 1/3.
    mapped = scaled_reward(-1, m) + 0.5 * scaled_reward(20, m) + 0.25 * terminal_value(m, 0.5)
    assert mapped == pytest.approx(9 / 60 + 1 / 3)
    assert unscaled_value(mapped, m, 0.5) == pytest.approx(9.0)


def test_without_a_map_no_further_reward_is_worth_zero():
    assert terminal_value(None, 0.9) == 0.0


@pytest.mark.parametrize(
    ("low", "high", "discount", "message"),
    [(1, 0, 0.9, "low <= high"), (0, np.inf, 0.9, "finite"), (-1, 0, 1.0, "discount")],
)
def test_bad_reward_ranges_are_refused(low, high, discount, message):
    with pytest.raises(ValueError, match=message):
        reward_map(low, high, discount)


rewards = st.floats(-1e3, 1e3, allow_nan=False)


@settings(max_examples=200, deadline=None)
@given(
    low=rewards,
    width=st.floats(1e-3, 1e3),
    discount=st.floats(0.0, 0.99),
    episodes=st.lists(st.lists(st.floats(0, 1), min_size=1, max_size=12), min_size=2, max_size=2),
)
def test_reward_map_keeps_the_order_of_returns_and_values_in_unit_interval(
    low, width, discount, episodes
):
    high = low + width
    m = reward_map(low, high, discount)

    def mapped_return(fractions):
        rs = [low + f * width for f in fractions]
        g = sum(discount**t * r for t, r in enumerate(rs))
        g_mapped = sum(discount**t * scaled_reward(r, m) for t, r in enumerate(rs))
        g_mapped += discount ** len(rs) * terminal_value(m, discount)  # then no reward
        return g, g_mapped

    (g1, m1), (g2, m2) = (mapped_return(e) for e in episodes)
    for value in (m1, m2):
        assert -1e-9 <= value <= 1 + 1e-9
    if g1 < g2 - 1e-6 * max(1.0, abs(g1), abs(g2)):
        assert m1 < m2


@settings(max_examples=200, deadline=None)
@given(
    q=st.floats(0, 1),
    reward=st.floats(-50, 50),
    next_q=st.floats(0, 1),
    discount=st.floats(0.0, 0.99),
    rate=st.floats(0, 1),
)
def test_mapped_q_update_keeps_q_in_unit_interval(q, reward, next_q, discount, rate):
    m = reward_map(-50, 50, discount)
    td = scaled_reward(reward, m) + discount * next_q - q
    assert 0.0 <= mapped_q_update(q, td, rate) <= 1.0


def test_mapped_q_update_by_hand():
    assert mapped_q_update(0.98, 0.01, 0.1) == pytest.approx(0.981)  # (2) would give 0.98002


def test_a_widened_range_moves_reward_templates_exactly():
    old = reward_map(0, 1, 0.9)
    new, k, c = widened_map(old, -3.0, 0.9)
    assert new.low == -3 and new.high == 1
    for q in (0.0, 0.3, 1.0):
        task_value = unscaled_value(q, old, 0.9)
        assert k * q + c == pytest.approx(task_value * new.scale + new.offset / 0.1)
    # In an agent: one node's R = (w, 1 - u) for the interval [w, u] moves to [k w + c, k u + c].
    scaler = RewardScaler("observed", 0.9)
    net = FusionART((1, 1, 2))
    net.learn([np.ones(1), np.ones(1), np.array([0.2, 0.5])], (0.0, 0.0, 0.0))
    scaler.scaled(-3.0, net)
    np.testing.assert_allclose(net.templates()[0, 2:], [k * 0.2 + c, 1 - (k * 0.5 + c)])


def test_td_error_polarity():
    assert td_error_polarity(0.01) == 1
    assert td_error_polarity(0.0) == 0
    assert td_error_polarity(-0.5) == 0


def test_a_reward_outside_unit_interval_without_a_map_is_named_not_clipped():
    env = gym.make("CliffWalking-v1")
    agent = make_agent("td-falcon", env, reward_range=None)
    obs, info = env.reset(seed=0)
    with pytest.raises(ValueError, match=r"reward -1.0 is outside \[0, 1\].*reward_range="):
        agent.observe(obs, 0, -1.0, obs, False, False, info)
    agent = make_agent("td-falcon", env, reward_range=(-1, 0))
    with pytest.raises(ValueError, match=r"outside the declared reward_range \[-1.0, 0.0\]"):
        agent.observe(obs, 0, -100.0, obs, False, False, info)


def test_reward_range_is_found_on_a_clip_reward_wrapper():
    env = gym.wrappers.ClipReward(gym.make("CliffWalking-v1"), -2.0, 0.0)
    assert find_reward_range(env) == (-2.0, 0.0)
    assert find_reward_range(gym.make("CliffWalking-v1")) is None
    assert generic_defaults(env)["reward_range"] == (-2.0, 0.0)
    assert make_agent("td-falcon", env).config.reward_range == (-2.0, 0.0)
    assert make_agent("td-falcon", gym.make("Taxi-v4")).config.reward_range == "observed"


def test_generic_defaults_apply_off_the_paper_domains_only():
    taxi = make_agent("fl-falcon-polarizedq", gym.make("Taxi-v4"))
    for name, value in GENERIC_DEFAULTS.items():
        assert getattr(taxi.config, name) == value
    mine = make_agent("fl-falcon-polarizedq", gym.make("flfalcon/Minefield-v0"))
    table_one = FalconConfig()
    for name in (*GENERIC_DEFAULTS, "reward_range"):
        assert getattr(mine.config, name) == getattr(table_one, name)
    # Overrides win over the generic defaults.
    assert make_agent("td-falcon", gym.make("Taxi-v4"), discount=0.5).config.discount == 0.5
    # Q-learning gets FALCON's discount and ε schedule off the paper's domains (SPEC §4), and
    # the textbook 0 for the terminal and initial values; its learning rate stays its own.
    q_taxi = make_agent("q-learning", gym.make("Taxi-v4")).config
    for name, value in GENERIC_Q_LEARNING_DEFAULTS.items():
        assert getattr(q_taxi, name) == value
    assert q_taxi.discount == GENERIC_DEFAULTS["discount"]
    assert q_taxi.td_learning_rate == QLearningConfig().td_learning_rate
    q_mine = make_agent("q-learning", gym.make("flfalcon/Minefield-v0")).config
    assert q_mine == QLearningConfig()


# ---------------------------------------------------------------- spaces


def test_bounded_box_is_scaled_and_complement_coded():
    space = gym.spaces.Box(np.array([0.0, -2.0]), np.array([1.0, 2.0]), dtype=np.float64)
    encoder = ObservationEncoder(space)
    np.testing.assert_allclose(encoder.encode(np.array([0.25, 1.0])), [0.25, 0.75, 0.75, 0.25])
    with pytest.raises(ValueError, match=r"outside the space's bounds \[-2.0, 2.0\]"):
        encoder.encode(np.array([0.0, 3.0]))


_BOX_VALUES = st.floats(-4.0, 4.0, allow_nan=False, width=32) | st.sampled_from(
    [-4.0, 4.0, 0.0, np.nextafter(np.float32(4.0), np.float32(0.0))]
)


@pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")
@settings(max_examples=300, deadline=None)
@given(
    values=st.lists(_BOX_VALUES, min_size=6, max_size=6),
    dtype=st.sampled_from([np.float32, np.float64]),
    shape=st.sampled_from([(6,), (2, 3)]),
    bad=st.sampled_from([None, np.nan, 5.0, -4.5]),
)
def test_the_compiled_box_encoding_is_the_numpy_one_bit_for_bit(values, dtype, shape, bad):
    # Bounds with an exact and an inexact span, and a one-hot group after continuous parts.
    low = np.array([-4.0, 0.0, -1.0, -3.0, -4.0, -4.0]).reshape(shape)
    high = np.array([4.0, 3.0, 4.0, 0.1, 4.0, 4.0]).reshape(shape)
    space = gym.spaces.Box(low.astype(dtype), high.astype(dtype), dtype=dtype)
    groups = ((4, 6),)
    compiled = ObservationEncoder(space, groups)
    reference = ObservationEncoder(space, groups, compiled=False)
    assert compiled._compiled and not reference._compiled
    obs = np.clip(np.array(values, dtype=dtype).reshape(shape), low, high).astype(dtype)
    if bad is not None:
        obs.flat[2] = bad
        with pytest.raises(ValueError) as expected:
            reference.encode(obs)
        with pytest.raises(ValueError, match=re.escape(str(expected.value))):
            compiled.encode(obs)
        return
    state, want = compiled.encode(obs), reference.encode(obs)
    assert state.dtype == want.dtype and state.tobytes() == want.tobytes()
    # The norm the compiled pass sums as it goes is equations.norm's, bit for bit.
    with_norm, total = compiled.encode_with_norm(obs)
    want_total = reference.encode_with_norm(obs)[1]
    assert with_norm.tobytes() == want.tobytes()
    assert type(total) is float and total.hex() == float(norm(want)).hex() == want_total.hex()


@pytest.mark.parametrize("dtype", [">f4", ">f8", np.float16, np.int64])
def test_box_observations_numba_cannot_read_take_the_numpy_path(dtype):
    space = gym.spaces.Box(0.0, 4.0, shape=(3,), dtype=np.float64)
    compiled = ObservationEncoder(space)
    obs = np.array([0.0, 1.0, 4.0]).astype(dtype)
    want = ObservationEncoder(space, compiled=False).encode(obs)
    assert compiled.encode(obs).tobytes() == want.tobytes()
    np.testing.assert_array_equal(want, [0.0, 0.25, 1.0, 1.0, 0.75, 0.0])


def test_unbounded_box_uses_running_bounds_then_clips_with_a_warning():
    space = gym.spaces.Box(-np.inf, np.inf, shape=(1,))
    encoder = ObservationEncoder(space, running_bounds_steps=3)
    assert not encoder.frozen
    for value in (0.0, 4.0, 2.0):
        encoder.encode(np.array([value], dtype=np.float32))
    assert encoder.frozen and encoder.low[0] == 0.0 and encoder.high[0] == 4.0
    np.testing.assert_allclose(encoder.encode(np.array([1.0], dtype=np.float32)), [0.25, 0.75])
    with pytest.warns(RuntimeWarning, match=r"x\[0\] = 8.0 is outside the running bounds"):
        state = encoder.encode(np.array([8.0], dtype=np.float32))
    np.testing.assert_allclose(state, [1.0, 0.0])
    assert encoder.clipped == 1
    with pytest.raises(ValueError, match="NaN or inf"):
        encoder.encode(np.array([np.inf], dtype=np.float32))


def test_huge_bounds_are_running_bounds_and_user_bounds_replace_them():
    space = gym.spaces.Box(np.array([-1.0, -3e38]), np.array([1.0, 3e38]), dtype=np.float64)
    assert ObservationEncoder(space).running.tolist() == [1]
    encoder = ObservationEncoder(space, bounds=([-1, -10], [1, 10]))
    assert encoder.running.size == 0
    np.testing.assert_allclose(encoder.encode(np.array([0.0, 5.0])), [0.5, 0.75, 0.5, 0.25])
    with pytest.raises(ValueError, match="must give 2 lows and 2 highs"):
        ObservationEncoder(space, bounds=([0], [1]))


def test_discrete_with_a_start_is_one_hot():
    encoder = ObservationEncoder(gym.spaces.Discrete(3, start=-1))
    assert encoder.encode(np.int64(0)).tolist() == [0.0, 1.0, 0.0]
    with pytest.raises(ValueError, match=r"value 2 is outside -1..1"):
        encoder.encode(2)
    with pytest.raises(ValueError, match="must be one integer"):
        encoder.encode(0.5)


def test_multidiscrete_is_one_group_per_component():
    encoder = ObservationEncoder(gym.spaces.MultiDiscrete([2, 3], start=[0, 1]))
    assert encoder.encode(np.array([1, 3])).tolist() == [0, 1, 0, 0, 1]
    with pytest.raises(ValueError, match=r"value 0 is outside 1..3"):
        encoder.encode(np.array([1, 0]))
    with pytest.raises(ValueError, match=r"integers of shape \(2,\)"):
        encoder.encode(np.array([1, 1, 1]))


def test_multibinary_is_a_group_of_two_per_bit():
    encoder = ObservationEncoder(gym.spaces.MultiBinary(2))
    assert encoder.encode(np.array([1, 0], dtype=np.int8)).tolist() == [0, 1, 1, 0]
    with pytest.raises(ValueError, match=r"value 2 is outside 0..1"):
        encoder.encode(np.array([2, 0]))


def test_tuple_is_its_parts_in_order():
    space = gym.spaces.Tuple((gym.spaces.Discrete(2), gym.spaces.Box(0.0, 2.0, shape=(1,))))
    encoder = ObservationEncoder(space)
    # Continuous components first, then their complements, then the one-hot codes.
    assert encoder.encode((1, np.array([0.5]))).tolist() == [0.25, 0.75, 0.0, 1.0]
    assert encoder.labels == ["obs[0]=0", "obs[0]=1", "obs[1][0]"]
    with pytest.raises(ValueError, match="a Tuple of 2 parts"):
        encoder.encode((1,))


def test_dict_is_its_parts_in_key_order():
    space = gym.spaces.Dict({"pos": gym.spaces.Discrete(3), "speed": gym.spaces.Box(0.0, 1.0)})
    encoder = ObservationEncoder(space)
    assert encoder.encode({"pos": 2, "speed": np.array([0.1])}).tolist() == pytest.approx(
        [0.1, 0.9, 0, 0, 1]
    )
    with pytest.raises(ValueError, match=r"a dict with keys \['pos', 'speed'\], got \['pos'\]"):
        encoder.encode({"pos": 2})


def test_an_unsupported_space_says_what_to_do():
    with pytest.raises(ValueError, match="cannot encode a Text .*FlattenObservation"):
        ObservationEncoder(gym.spaces.Text(5))


def test_rules_read_blackjack_with_labels_from_the_space():
    env = gym.make("Blackjack-v1")
    agent = make_agent("td-falcon", env, seed=0)
    obs, info = env.reset(seed=0)
    next_obs, reward, terminated, truncated, info = env.step(0)
    agent.observe(obs, 0, reward, next_obs, terminated, truncated, info)
    (rule,) = agent.rules()
    names = [name for name, _, _ in rule.conditions]
    assert names == ["obs[0]", "obs[1]", "obs[2]"]
    assert [low for _, low, _ in rule.conditions] == [float(v) for v in obs]
    assert str(rule).startswith(f"IF obs[0] = {obs[0]} AND obs[1] = {obs[1]}")


def test_a_dict_agent_saves_and_loads(tmp_path):
    space = gym.spaces.Dict({"a": gym.spaces.MultiDiscrete([2, 2]), "b": gym.spaces.MultiBinary(1)})
    agent = FalconAgent(space, gym.spaces.Discrete(2), seed=0)
    obs = {"a": np.array([1, 0]), "b": np.array([1], dtype=np.int8)}
    agent.observe(obs, 1, 0.5, obs, False, False, {})
    loaded = flfalcon.load_agent(agent.save(tmp_path / "dict.npz"))
    assert loaded.observation_space == space
    assert [str(r) for r in loaded.rules()] == [str(r) for r in agent.rules()]


# ---------------------------------------------------------------- trials that end


class _Endless(gym.Env):
    """An environment that never ends an episode on its own."""

    observation_space = gym.spaces.Discrete(1)
    action_space = gym.spaces.Discrete(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return 0, {}

    def step(self, action):
        return 0, 0.0, False, False, {}


def test_the_step_cap_ends_an_endless_trial():
    agent = make_agent("td-falcon", _Endless(), seed=0)
    history = agent.learn(_Endless(), trials=2, max_trial_steps=7)
    assert history.column("steps").tolist() == [7, 7]
    assert history.column("outcome").tolist() == ["timeout", "timeout"]


def test_an_env_without_a_time_limit_gets_the_default_cap():
    agent = make_agent("monte-carlo", _Endless(), seed=0)
    assert agent.learn(_Endless(), trials=1)[0].steps == DEFAULT_MAX_TRIAL_STEPS


def test_the_envs_time_limit_is_respected():
    env = gym.wrappers.TimeLimit(_Endless(), max_episode_steps=12)
    agent = make_agent("monte-carlo", env, seed=0)
    assert agent.learn(env, trials=1)[0].steps == 12
    assert agent.learn(env, trials=1, max_trial_steps=5)[0].steps == 5
    with pytest.raises(ValueError, match="max_trial_steps must be a positive integer"):
        agent.learn(env, trials=1, max_trial_steps=0)


# ---------------------------------------------------------------- learning, seeded


def _mean_return(preset, env_id, trials, seeds, last, **kwargs):
    means = []
    for seed in seeds:
        env = gym.make(env_id, **kwargs)
        agent = make_agent(preset, env, seed=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # running-bounds clipping notices
            history = agent.learn(env, trials=trials, seed=100 + seed)
        means.append(history.column("episode_return")[-last:].mean())
    return float(np.mean(means))


def test_polarizedq_beats_random_on_cliffwalking():
    """Rewards outside [0, 1] (-1 a step, -100 at the cliff), generic defaults, 200-step cap."""
    kwargs = {"max_episode_steps": 200}
    learned = _mean_return("fl-falcon-polarizedq", "CliffWalking-v1", 150, (0, 1), 30, **kwargs)
    random = _mean_return("monte-carlo", "CliffWalking-v1", 150, (0, 1), 30, **kwargs)
    # Random loses about -1,900 per 200 steps; the learner must do at least 2x better.
    assert learned > random / 2, (learned, random)


def test_td_falcon_finds_the_optimal_cliffwalking_path():
    """Rewards of -1 and -100, mapped: after 300 trials (about 15,000 steps) the greedy policy
    of td-falcon on the generic defaults walks the 13-step path along the cliff, the optimum,
    on both seeds; the random policy loses about -2,000 a 200-step episode."""
    for seed in (0, 1):
        env = gym.make("CliffWalking-v1", max_episode_steps=200)
        agent = make_agent("td-falcon", env, seed=seed)
        agent.learn(env, trials=300, seed=1000 + seed)
        obs, info = env.reset(seed=10_000)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, info = env.step(agent.predict(obs, info))
            total += reward
            done = terminated or truncated
        assert total == -13.0, (seed, total)


def test_td_falcon_beats_random_on_cartpole_with_running_bounds():
    learned = _mean_return("td-falcon", "CartPole-v1", 150, (0, 1), 30)
    random = _mean_return("monte-carlo", "CartPole-v1", 150, (0, 1), 30)
    # Random balances about 21 steps. 150 trials are about 3,500 steps, little for CartPole
    # (docs/classic.md): the learner must balance at least 10 % longer (it does about 20 %).
    assert learned > 1.1 * random, (learned, random)


# ---------------------------------------------------------------- the classic suite


def test_the_classic_suite_has_every_environment_and_system_of_the_issue():
    from flfalcon.experiments.classic import classic_experiments

    experiments = {e.env_id: e for _, e in classic_experiments()}
    assert set(experiments) == {
        "Taxi-v4",
        "CliffWalking-v1",
        "FrozenLake-v1",
        "FrozenLake8x8-v1",
        "CartPole-v1",
        "MountainCar-v0",
        "Acrobot-v1",
        "Blackjack-v1",
        "flfalcon/MiniGridSymbolic-v0",
    }
    falcon = {"td-falcon", "fl-falcon-polarizedq", "fl-falcon-estq", "monte-carlo"}
    for env_id, e in experiments.items():
        assert e.runs >= 10
        presets = {s.preset for s in e.systems}
        discrete = env_id not in ("CartPole-v1", "MountainCar-v0", "Acrobot-v1")
        assert presets == (falcon | {"q-learning"} if discrete else falcon), env_id
        assert all(not s.overrides for s in e.systems)  # the generic defaults, untouched


def test_first_trial_reaching_a_return_by_hand():
    from flfalcon.experiments.classic import first_trial_reaching_return

    returns = np.array([0.0, 10.0, 20.0, 30.0])
    assert first_trial_reaching_return(returns, 15.0, 2) == 3  # mean of trials 2-3 is 15
    assert first_trial_reaching_return(returns, 26.0, 2) is None
    assert first_trial_reaching_return(returns[:1], 0.0, 2) is None


def test_curves_by_steps_by_hand():
    from flfalcon.experiments.classic import curves_by_steps

    # Run 1 takes 1 step a trial, run 2 takes 2; both curves go 0 then 1. On the grid 0, 1, 2
    # (up to the shorter run's 2 steps) run 1 reads 0, 0, 1 and run 2 reads 0, 0, 0.
    data = [{"steps": np.array([1, 1])}, {"steps": np.array([2, 2])}]
    grid, mean, std = curves_by_steps(data, np.array([[0.0, 1.0], [0.0, 1.0]]), points=3)
    assert grid.tolist() == [0.0, 1.0, 2.0]
    assert mean.tolist() == [0.0, 0.0, 0.5]
    assert std.tolist() == [0.0, 0.0, 0.5]


# ---------------------------------------------------------------- MiniGrid, symbolic


def test_symbolic_minigrid_observes_cell_and_heading_by_hand():
    pytest.importorskip("minigrid")
    env = gym.make("flfalcon/MiniGridSymbolic-v0", env_id="MiniGrid-Empty-5x5-v0")
    assert env.observation_space == gym.spaces.MultiDiscrete([5, 5, 4])
    obs, _ = env.reset(seed=0)
    # Empty-5x5 starts the agent in the top-left free cell (1, 1), facing east (0).
    assert obs.tolist() == [1, 1, 0]
    obs, *_ = env.step(2)  # forward: one cell east
    assert obs.tolist() == [2, 1, 0]
    obs, *_ = env.step(1)  # turn right: now facing south
    assert obs.tolist() == [2, 1, 1]
    obs, *_ = env.step(2)
    obs, *_ = env.step(2)  # two cells south: the goal at (3, 3) is one cell east of here
    assert obs.tolist() == [2, 3, 1]
    env.step(0)  # turn left: east again
    obs, reward, terminated, truncated, _ = env.step(2)
    assert obs.tolist()[:2] == [3, 3] and terminated and not truncated
    # MiniGrid's reward: 1 - 0.9 * steps / max_steps, 6 steps of 100.
    assert reward == pytest.approx(1 - 0.9 * 6 / 100)
    agent = make_agent("td-falcon", env)
    assert agent.encoder.size == 5 + 5 + 4  # three one-hot groups
    agent.learn(env, trials=1, seed=0)
    # Every rule names one value of each group, labelled from the space.
    text = str(agent.rules()[0])
    assert text.startswith("IF obs[0] = 1 AND obs[1] = 1 AND obs[2] = ") and "THEN action" in text


def test_symbolic_minigrid_observes_doorkey_key_and_door_by_hand():
    pytest.importorskip("minigrid")
    env = gym.make("flfalcon/MiniGridSymbolic-v0", env_id="MiniGrid-DoorKey-5x5-v0")
    assert env.observation_space == gym.spaces.MultiDiscrete([5, 5, 4, 2, 3, 5, 5, 5, 5])
    # Seed 0: the agent at (1, 3) facing west, the key at (1, 2), the locked door at (2, 1),
    # the goal at (3, 3). Observation: cell, heading, key carried, door state, key, door.
    obs, _ = env.reset(seed=0)
    assert obs.tolist() == [1, 3, 2, 0, 2, 1, 2, 2, 1]
    right, forward, pickup, toggle = 1, 2, 3, 5
    expected = [
        (right, [1, 3, 3, 0, 2, 1, 2, 2, 1]),  # facing north, the key ahead
        (pickup, [1, 3, 3, 1, 2, 0, 0, 2, 1]),  # carried: the key's cell reads (0, 0)
        (forward, [1, 2, 3, 1, 2, 0, 0, 2, 1]),
        (forward, [1, 1, 3, 1, 2, 0, 0, 2, 1]),
        (right, [1, 1, 0, 1, 2, 0, 0, 2, 1]),  # facing the locked door (state 2)
        (toggle, [1, 1, 0, 1, 0, 0, 0, 2, 1]),  # the key opens it (state 0)
        (forward, [2, 1, 0, 1, 0, 0, 0, 2, 1]),  # in the doorway
        (forward, [3, 1, 0, 1, 0, 0, 0, 2, 1]),
        (right, [3, 1, 1, 1, 0, 0, 0, 2, 1]),
        (forward, [3, 2, 1, 1, 0, 0, 0, 2, 1]),
    ]
    for action, values in expected:
        obs, reward, terminated, truncated, _ = env.step(action)
        assert obs.tolist() == values and reward == 0 and not terminated, action
    obs, reward, terminated, truncated, _ = env.step(forward)  # onto the goal
    assert obs.tolist()[:2] == [3, 3] and terminated and not truncated
    assert reward == pytest.approx(1 - 0.9 * 11 / 250)  # 11 steps of DoorKey-5x5's 250
    # Another layout moves the door: seed 1's door row, read from MiniGrid's own grid.
    obs, _ = env.reset(seed=1)
    base = env.unwrapped
    cells = [(x, y) for x in range(5) for y in range(5)]
    door = [c for c in cells if getattr(base.grid.get(*c), "type", None) == "door"]
    assert [tuple(obs[7:9].tolist())] == door and obs[4] == 2


def test_symbolic_minigrid_refuses_layouts_it_cannot_represent():
    pytest.importorskip("minigrid")
    with pytest.raises(ValueError, match="MiniGrid-Empty-\\* and MiniGrid-DoorKey-\\*.*FourRooms"):
        gym.make("flfalcon/MiniGridSymbolic-v0", env_id="MiniGrid-FourRooms-v0")
    # A grid that holds what the observation leaves out is refused at reset, not observed.
    from minigrid.core.world_object import Ball

    env = gym.make("flfalcon/MiniGridSymbolic-v0", env_id="MiniGrid-DoorKey-5x5-v0")
    base = env.unwrapped
    make_grid = base._gen_grid

    def with_a_ball(width, height):
        make_grid(width, height)
        base.grid.set(3, 1, Ball("red"))

    base._gen_grid = with_a_ball
    with pytest.raises(ValueError, match="ball at \\(3, 1\\)"):
        env.reset(seed=0)


def test_td_falcon_learns_doorkey_through_the_symbolic_observation():
    # Measured, mean return over trials 101-150 of 150: td-falcon 0.864, 0.268 and 0.652 on
    # seeds 0, 1 and 2; uniformly random actions 0.03 over 300 episodes, 0.003 to 0.091 over
    # 50-trial blocks. Observed by cell and heading alone, DoorKey was not learnable (0.00).
    # The threshold, random + 0.2, lies under the slowest seed's return, so a change that only
    # reshuffles the run passes and one that loses the key or the door from the state fails.
    pytest.importorskip("minigrid")

    def late_return(name, trials):
        env = gym.make("flfalcon/MiniGridSymbolic-v0", env_id="MiniGrid-DoorKey-5x5-v0")
        agent = make_agent(name, env, seed=0)
        return agent.learn(env, trials=trials, seed=0).column("episode_return")[-50:].mean()

    falcon = late_return("td-falcon", 150)
    random = late_return("monte-carlo", 50)  # random play does not learn: 50 trials will do
    assert falcon > random + 0.2, (falcon, random)


def test_an_image_that_collapses_into_a_node_per_action_is_warned_about():
    pytest.importorskip("minigrid")
    from minigrid.wrappers import ImgObsWrapper

    env = ImgObsWrapper(gym.make("MiniGrid-Empty-5x5-v0"))
    assert env.observation_space.shape == (7, 7, 3)
    agent = make_agent("td-falcon", env, seed=0)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        history = agent.learn(env, 30, seed=0)
    messages = [str(w.message) for w in caught if "cannot be told apart" in str(w.message)]
    assert history.column("steps").sum() > 1000
    assert agent.code_population <= 14  # 7 actions: two nodes each at most
    assert len(messages) == 1  # once, after 1000 learning steps
    assert "147-value box observation" in messages[0]


def test_the_separation_check_speaks_only_when_the_states_clearly_collapse():
    image = ObservationEncoder(gym.spaces.Box(0, 255, (7, 7, 3), dtype=np.uint8))
    assert image.inseparable_states_message(7, 7, 1000) is not None
    assert image.inseparable_states_message(15, 7, 1000) is None  # over 2 nodes an action
    # A few continuous values (CartPole's 4) or one-hot groups (Taxi's 500 states) separate
    # states exactly or by intervals, however few nodes.
    for space in (gym.spaces.Box(-1, 1, (4,)), gym.spaces.Discrete(500)):
        assert ObservationEncoder(space).inseparable_states_message(2, 2, 1000) is None


def test_scalar_observation_bounds_bound_every_component():
    env = gym.make("CartPole-v1")
    agent = make_agent("td-falcon", env, observation_bounds=(0, 10))
    assert agent.encoder.low.tolist() == [0.0] * 4 and agent.encoder.high.tolist() == [10.0] * 4
    assert agent.encoder.running.size == 0  # no running bounds: the user's replace them
    np.testing.assert_allclose(
        agent.encoder.encode(np.array([5.0, 0.0, 10.0, 2.5], dtype=np.float32)),
        [0.5, 0.0, 1.0, 0.25, 0.5, 1.0, 0.0, 0.75],
    )
    # A number on one side, a list on the other; and it is saved as it was given.
    mixed = make_agent("td-falcon", env, observation_bounds=(-5, [1, 2, 3, 4]))
    assert mixed.encoder.low.tolist() == [-5.0] * 4
    assert mixed.encoder.high.tolist() == [1.0, 2.0, 3.0, 4.0]
    assert FalconConfig.from_dict(agent.config.to_dict()).observation_bounds == (0.0, 10.0)
    with pytest.raises(ValueError, match="two numbers .* or two lists of numbers"):
        make_agent("td-falcon", env, observation_bounds=("low", "high"))
