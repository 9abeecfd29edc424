"""predict(deterministic=False): the exploring policy at the agent's ε, learning nothing."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest

from flfalcon.agents import make_agent

MASK = np.array([True, False, True, True])


def masked_frozenlake():
    return gym.make("FrozenLake-v1", is_slippery=False)


def trained(preset: str, **overrides):
    env = masked_frozenlake()
    agent = make_agent(preset, env, seed=3, **overrides)
    agent.learn(env, trials=150, seed=0)
    return agent


def counts(agent, obs, info, n=3000, deterministic=False):
    actions = [agent.predict(obs, info, deterministic=deterministic) for _ in range(n)]
    return np.bincount(actions, minlength=4) / n


@pytest.mark.parametrize("preset", ["td-falcon", "q-learning"])
def test_epsilon_one_is_the_random_valid_policy(preset):
    agent = trained(preset)
    agent._epsilon = 1.0
    share = counts(agent, 0, {"action_mask": MASK})
    assert share[1] == 0.0  # never an invalid action
    assert np.allclose(share[MASK], 1 / 3, atol=0.03)


@pytest.mark.parametrize("preset", ["td-falcon", "q-learning"])
def test_epsilon_zero_is_the_greedy_policy(preset):
    agent = trained(preset)
    agent._epsilon = 0.0
    compared = 0
    for state in range(16):
        q = agent.q_values(state)
        if np.count_nonzero(q == q.max()) > 1:
            continue  # ties: drawn at random with deterministic=False, by design
        greedy = agent.predict(state, deterministic=True)
        assert all(agent.predict(state, deterministic=False) == greedy for _ in range(20))
        compared += 1
    assert compared >= 3


def test_deterministic_false_follows_epsilon_on_a_fixed_seed():
    agent = trained("q-learning")
    state = 14  # next to the goal: learned, one greedy action
    greedy = agent.predict(state, deterministic=True)
    q = agent.q_values(state)
    assert np.count_nonzero(q == q.max()) == 1
    agent._epsilon = 0.4
    share = counts(agent, state, None, n=4000)
    # Greedy with probability 1 - ε, plus ε / 4 of the random draws.
    assert share[greedy] == pytest.approx(0.6 + 0.4 / 4, abs=0.025)
    # The same seed gives the same draws.
    again = trained("q-learning")
    again._epsilon = 0.4
    assert np.array_equal(counts(again, state, None, n=4000), share)


@pytest.mark.parametrize("preset", ["td-falcon", "q-learning"])
def test_deterministic_false_learns_nothing(preset):
    agent = trained(preset)
    population, epsilon = agent.code_population, agent.epsilon
    for state in range(16):
        agent.predict(state, deterministic=False)
    assert agent.code_population == population and agent.epsilon == epsilon
    assert agent._trials_done == 150


def test_deterministic_true_is_unchanged_by_epsilon():
    agent = trained("td-falcon")
    before = [agent.predict(s) for s in range(16)]
    agent._epsilon = 1.0
    assert [agent.predict(s) for s in range(16)] == before
