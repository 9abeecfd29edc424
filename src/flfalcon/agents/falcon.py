"""TD-FALCON (Algorithm 2) and its FL-FALCON enhancements, as one configurable agent.

One step of :meth:`FalconAgent.observe` reads top to bottom as Algorithm 2 and §IV write it:

1. Q(s, a) and max_a' Q(s', a') from the network (PERFORM-mode lookups);
2. bounded Q-learning, eqs. (2)(3), with the success / failure terminal values;
3. the Q estimate: as is, polarized by QPolar (4), or raised by Certainty-Q (5);
4. with PolarizedQ, the reward vigilance adapts now, by (6) or BiReward;
5. LEARN: the network learns (S, A, R = (Q, 1 − Q)) by eq. (1) or BiLearn (7);
6. confidence reinforcement of the node that learned;
7. with estQ, the reward vigilance adapts from the learned Q, for the next step.

Every lookup shares one pass over the state templates: the action field is one-hot (or all
ones) and the reward field has two values, so their overlaps are read straight from the
template rows. That gives bit-for-bit the search :meth:`FusionART.search` would do.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import warnings
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from flfalcon.agents import falcon_step
from flfalcon.agents.base import (
    SUCCESS,
    Agent,
    action_mask_of,
    check_action,
    check_reward,
    info_dict,
    outcome_of,
)
from flfalcon.agents.config import FalconConfig
from flfalcon.agents.encoding import SEPARATION_CHECK_STEPS, ObservationEncoder, observation_key
from flfalcon.agents.model_file import (
    FALCON_INITIAL_NODES,
    MAX_MODEL_MEMORY,
    describe_bytes,
    initial_network_bytes,
)
from flfalcon.agents.rewards import RewardScaler
from flfalcon.art import UNCOMMITTED, FusionART
from flfalcon.rules import (
    MissingPolarityWarning,
    QPolarState,
    advantage_polarity,
    bidirectional_vigilance,
    bootstrap_value,
    bounded_q_update,
    certainty,
    certainty_q,
    commit_tolerant_vigilance,
    default_polarity,
    downward_vigilance,
    graded_polarization,
    mapped_q_update,
    qpolar_step,
    td_error_polarity,
    temporal_difference_error,
    unscaled_value,
)
from flfalcon.rules.bounded_q import assigned_terminal_q

STATE, ACTION, REWARD = 0, 1, 2
_STATE_AND_ACTION = np.array([STATE, ACTION])
_ALL_FIELDS = np.array([STATE, ACTION, REWARD])
_STATE_ONLY = np.array([STATE])
# How many encoded observations an agent keeps (about 1 MB for the minefield's 18 values).
_ENCODED_STATES = 8192
# What _polarity returns where the step itself decides: from the TD error, or by advantage.
_FROM_TD_ERROR, _FROM_ADVANTAGE = -1, -2
# No array was looked up last: a sentinel no observation (None included) is.
_NO_RECENT_STATE = (object(), None, None)
#: The most a new network may allocate for its first nodes: what a model file may hold by
#: default (1 GB), since a larger agent could not be loaded.
MAX_INITIAL_NETWORK_BYTES = MAX_MODEL_MEMORY


@dataclass(frozen=True)
class Rule:
    """One committed node read as an IF-THEN rule.

    Attributes
    ----------
    conditions : ``(name, low, high)`` per observation component the rule depends on, in the
        space's units. Names come from the environment's ``observation_labels`` when it has
        them, else from the space (``obs[0]``, ``x[3]``). A component of a one-hot group named
        ``"group=value"`` (the minefield's ``"bearing=left"``) reads as ``group = value``.
    action : the environment's action the rule recommends.
    q_value : the node's Q, in [0, 1], as bounded Q-learning keeps it.
    confidence : the node's confidence c, in [0, 1].
    q_return : the same Q as a discounted return in the environment's reward units: Q itself
        where rewards are used as they are (the paper's domains, rewards in [0, 1]), the
        reward map undone elsewhere (:func:`flfalcon.rules.unscaled_value`).
    """

    conditions: tuple[tuple[str, float, float], ...]  # (observation component, low, high)
    action: int
    q_value: float
    confidence: float
    q_return: float | None = None

    def __str__(self) -> str:
        parts = []
        for name, low, high in self.conditions:
            group, is_value, value = name.partition("=")
            if is_value and low == high == 1.0:
                parts.append(f"{group} = {value}")  # a one-hot group's component, set
            elif low == high:
                parts.append(f"{name} = {low:.3g}")
            else:
                parts.append(f"{name} in [{low:.3g}, {high:.3g}]")
        condition = " AND ".join(parts) if parts else "anything"
        value = f"Q = {self.q_value:.3f}"
        if self.q_return is not None:
            value += f", return {self.q_return:.3g}"
        return f"IF {condition} THEN action {self.action} ({value})"


class FalconAgent(Agent):
    """A TD-FALCON or FL-FALCON agent; which one is set by :class:`FalconConfig`'s switches.

    Parameters
    ----------
    observation_space : any space :class:`~flfalcon.agents.encoding.ObservationEncoder` takes.
    action_space : a ``Discrete`` space (any ``start``).
    config : the hyperparameters; Table I defaults when omitted.
    seed : seeds the agent's own generator (exploration and tie-breaks).
    one_hot_groups : observation components that are one-hot codes, left uncomplemented.
    observation_labels : names of the observation components, for :meth:`rules`.
    """

    # Learning steps this agent object has taken, for the one check of the state encoding
    # (_warn_if_states_inseparable); a class default, so agents made any way start at 0.
    _steps_observed = 0

    def __init__(
        self,
        observation_space: gym.spaces.Space,
        action_space: gym.spaces.Space,
        config: FalconConfig | None = None,
        seed: int = 0,
        one_hot_groups=(),
        observation_labels=None,
    ) -> None:
        super().__init__(action_space, seed)
        self.config = config if config is not None else FalconConfig()
        self.config.validate()
        if self.config.initial_q_rule == "zero_return":  # the agent moves initial_q: a copy
            self.config = dataclasses.replace(self.config)
        self.observation_space = observation_space
        self.one_hot_groups = tuple(tuple(int(v) for v in g) for g in one_hot_groups)
        c = self.config
        # one_hot_coding reads the one-hot groups a Box declares (the paper's domains). A
        # Discrete part is always plain one-hot: complement-coded, two of its n values would
        # match at (n - 2) / n, above any usual ρ^1 once n > 40 (Taxi has 500).
        self.encoder = ObservationEncoder(
            observation_space,
            self.one_hot_groups if c.one_hot_coding == "plain" else (),
            labels=observation_labels,
            bounds=c.observation_bounds,
            running_bounds_steps=c.running_bounds_steps,
            compiled=c.search_kernel != "numpy",
        )
        self.observation_labels = observation_labels
        inputs = self.encoder.size + self.n_actions + 2
        needed = initial_network_bytes(inputs)
        if needed > MAX_INITIAL_NETWORK_BYTES:  # not a MemoryError deep in numpy
            raise ValueError(
                f"a FALCON network of {inputs} inputs ({self.n_actions} actions, "
                f"{self.encoder.size} state values) would take {describe_bytes(needed)} for "
                f"its first {FALCON_INITIAL_NODES} nodes, above the cap of "
                f"{describe_bytes(MAX_INITIAL_NETWORK_BYTES)}; use fewer actions or a smaller "
                "observation"
            )
        self.network = FusionART(
            (self.encoder.size, self.n_actions, 2),
            choice_parameters=c.choice_parameters,
            contributions=c.contributions,
            learning_rates=(c.state_learning_rate, c.action_learning_rate, c.reward_learning_rate),
            learning_rule=c.template_learning,
            match_tracking_step=c.match_tracking_step,
            overwrite_on_perfect_mismatch=c.overwrite_on_perfect_mismatch,
            initial_confidence=c.initial_confidence,
            confidence_reinforcement_rate=c.confidence_reinforcement_rate,
            confidence_decay_rate=c.confidence_decay_rate,
            pruning_confidence_threshold=c.pruning_confidence_threshold,
            pruning_age_threshold=c.pruning_age_threshold,
            kernel=c.search_kernel,
        )
        self._epsilon = float(c.initial_epsilon)
        self._adaptive = c.reward_vigilance_adaptation != "none"
        self._reward_vigilance = float(
            c.initial_reward_vigilance if self._adaptive else c.learn_reward_vigilance
        )
        # QPolar's Q_g and Q_b, as floats: the compiled step returns them every step.
        self._good_q, self._bad_q = float(c.initial_good_q), float(c.initial_bad_q)
        self._previous_reward: float | None = None
        # The warning of a step without info["polarity"], armed by warn_without_polarity.
        self._missing_polarity_message: str | None = None
        # qpolar_scope "state_action": (observation key, action) -> (Q_g, Q_b).
        self._qpolar_table: dict[tuple, tuple[float, float]] = {}
        # ρ^3 of performing: fixed, or NaN for the adapted one (the compiled step reads it so).
        adapted = self._adaptive and c.adapted_vigilance_modes == "learn_and_perform"
        self._perform_vigilance = math.nan if adapted else float(c.perform_reward_vigilance)
        self._dca_fields = _ALL_FIELDS if c.dca_choice_fields == "all" else _STATE_ONLY
        self._q_lookup_vigilances = c.q_lookup_vigilances()
        # Input norms |x^2|, |x^3| of the three kinds of lookup: one-hot A with R = (1, 1),
        # A = all ones with R = (1, 0), and one-hot A with R = (Q, 1 - Q).
        self._q_norms = (1.0, 2.0)
        self._dca_norms = (float(self.n_actions), 1.0)
        self._cache: dict[tuple, tuple[np.ndarray, float, np.ndarray]] = {}
        # Template row of Q, the reward field's first value (the next row holds 1 - Q).
        self._reward_row = self.encoder.size + self.n_actions
        self._encoded: dict[tuple, tuple[np.ndarray, float]] = {}
        # The compiled step (falcon_step) runs all of observe and the next act's DCA in one call,
        # with identical results; the numpy kernel keeps the readable step below as reference.
        self._compiled = falcon_step.AVAILABLE and self.network.kernel == "numba"
        self.rewards = RewardScaler(c.reward_range, c.discount)
        if self._compiled:
            falcon_step.announce_first_compile()  # once, and only when numba must compile
            self._step_floats, self._step_ints = falcon_step.parameter_vectors(c, self.network)
            self._network_parameters = self.network.kernel_parameters()
            # Observation key -> the state's entry (see _buffered_state: its overlap buffer
            # and what was read from it); the two most recently used states.
            self._buffers: dict = {}
            # The array the last lookup was for, its key and its entry: act(s) follows the
            # observe that looked s up as its s', and observe(s) follows act(s), each with the
            # very same array, so two of a step's three lookups need no key of their own.
            self._recent_state: tuple = _NO_RECENT_STATE
            self._all_valid = np.ones(self.n_actions, dtype=bool)
            # observe runs the next act's Direct Code Access on s' where act would run it:
            # with DCA action selection.
            self._dca_next = c.action_selection == "direct_code_access"
        self._follow_reward_map()

    # ------------------------------------------------------------------ properties

    @classmethod
    def for_env(cls, env: gym.Env, config: FalconConfig | None = None, seed: int = 0):
        """An agent for ``env``, taking the env's one-hot groups and labels if it has them."""
        unwrapped = env.unwrapped
        return cls(
            env.observation_space,
            env.action_space,
            config,
            seed,
            one_hot_groups=getattr(unwrapped, "one_hot_groups", ()),
            observation_labels=getattr(unwrapped, "observation_labels", None),
        )

    @property
    def code_population(self) -> int:
        return self.network.n_nodes

    @property
    def epsilon(self) -> float:
        return self._epsilon

    @property
    def qpolar(self) -> QPolarState:
        """QPolar's running values Q_g and Q_b, eq. (4)."""
        return QPolarState(self._good_q, self._bad_q)

    @qpolar.setter
    def qpolar(self, state: QPolarState) -> None:
        self._good_q, self._bad_q = float(state.good), float(state.bad)

    @property
    def reward_vigilance(self) -> float:
        """ρ^3 used in LEARN mode: the adapted value, or the fixed one without adaptation."""
        return self._reward_vigilance

    @property
    def perform_reward_vigilance(self) -> float:
        """ρ^3 used in PERFORM mode: the adapted value where it adapts for both, else fixed."""
        fixed = self._perform_vigilance
        return self._reward_vigilance if fixed != fixed else fixed

    # ------------------------------------------------------------------ state overlaps

    def _state(self, obs) -> tuple[np.ndarray, float, np.ndarray]:
        """The encoded state, its norm |S| and its overlap with every node's state template.

        Cached per observation, since one step looks up the same state several times; the
        cache is patched whenever a node learns and cleared when nodes are pruned.
        """
        if self._compiled:
            entry = self._buffered_state(obs)
            return entry[0], entry[1], entry[2][: self.network.n_nodes]
        key = observation_key(obs)  # None: not cached, and encode() says what is wrong
        entry = self._cache.get(key)
        if entry is None:
            if len(self._cache) >= 2:  # a step needs s and s' only
                del self._cache[next(iter(self._cache))]
            entry = (*self._encode(obs, key), None)
        x, state_norm, overlap = entry
        if overlap is None or overlap.size != self.network.n_nodes:
            overlap = self.network.field_overlap(STATE, x)
        entry = (x, state_norm, overlap)
        self._cache[key] = entry
        return entry

    def _encode(self, obs, key) -> tuple[np.ndarray, float]:
        """The encoded state and its norm |S|.

        Observations recur (a fixed minefield has only so many), so their encodings are kept;
        the overlaps depend on the network and are not.
        """
        encoded = self._encoded.get(key)
        if encoded is None:
            encoded = self.encoder.encode_with_norm(obs)
            # Running bounds still growing: the same observation may encode otherwise later.
            if key is not None and self.encoder.frozen:
                if len(self._encoded) >= _ENCODED_STATES:
                    self._encoded.clear()
                self._encoded[key] = encoded
        return encoded

    def _buffered_state(self, obs, compute: bool = True) -> list:
        """The compiled step's state cache: [x, |x|, overlap buffer, revision it is exact for,
        Q(s, ·), (revision, initial Q) that Q(s, ·) was read at, (revision, performing ρ^3,
        node, best action, ties) of a Direct Code Access the last observe ran on it].

        The buffer is as long as the network's capacity, so the compiled step can patch it in
        place, a committed node included. It is exact while the network's revision is the one
        stored; with ``compute`` a stale buffer is computed afresh, otherwise the caller (the
        compiled step) does it. Q(s, ·) is kept by :meth:`_buffered_q_values`.
        """
        net = self.network
        recent, key, entry = self._recent_state
        # The same array, and the same bytes in it (an env may write into the array it returned).
        if not (
            obs is recent
            and obs.tobytes() == key[2]
            and obs.shape == key[1]
            and obs.dtype.str == key[0]
        ):
            entry = self._lookup_buffered_state(obs)
        if entry[3] != net.revision:
            if entry[2].size < net.capacity:
                entry[2] = np.empty(net.capacity)
            if compute:
                falcon_step.state_overlap_into(
                    net.node_arrays()[0], net.n_nodes, 0, self.encoder.size, entry[0], entry[2]
                )
                entry[3] = net.revision
        return entry

    def _lookup_buffered_state(self, obs) -> list:
        """:meth:`_buffered_state`'s entry for ``obs``, found by its key or made afresh."""
        key = observation_key(obs)
        buffers = self._buffers
        entry = buffers.pop(key, None) if key is not None else None
        net = self.network
        if entry is None:
            buffer = None
            if len(buffers) >= 2:  # a step needs s and s' only; reuse the oldest one's buffer
                buffer = buffers.pop(next(iter(buffers)))[2]
            if buffer is None or buffer.size < net.capacity:
                buffer = np.empty(net.capacity)
            entry = [*self._encode(obs, key), buffer, -1, None, None, None]
        if key is not None:
            buffers[key] = entry  # the most recently used last
        # Only an array can be checked in place (its key says it is a numeric one).
        usable = key is not None and type(obs) is np.ndarray
        self._recent_state = (obs, key, entry) if usable else _NO_RECENT_STATE
        return entry

    def _buffered_q_values(self, entry: list) -> np.ndarray:
        """Q(s, ·) of a buffered state, read once per network revision (and initial Q).

        ``act`` reads it to explore and ``observe`` then needs Q(s, a) (and Certainty-Q all of
        Q(s, ·)) from the same, unchanged network: one batched search serves both.
        """
        net = self.network
        stamp = (net.revision, self.config.initial_q)
        if entry[5] != stamp:  # the entry comes from _buffered_state: its overlaps are exact
            entry[4] = self._q_all(entry[2][: net.n_nodes], entry[1])
            entry[5] = stamp
        return entry[4]

    def _after_learning(self, node: int, new_node: bool) -> None:
        """Keep the cached state overlaps exact after node ``node`` learned or was committed."""
        for key, (x, state_norm, overlap) in list(self._cache.items()):
            if overlap is None:  # worked out afresh at its next lookup
                continue
            value = self.network.node_field_overlap(node, STATE, x)
            if not new_node:
                overlap[node] = value  # in place: the cached tuple holds this array
            elif overlap.size == node:
                self._cache[key] = (x, state_norm, np.append(overlap, value))
            else:
                self._cache[key] = (x, state_norm, None)

    # ------------------------------------------------------------------ lookups

    def _q_lookup(self, state_overlap: np.ndarray, state_norm: float, action: int) -> float:
        """Q(s, a): S, one-hot A, R = (1, 1); choice over S and A.

        The vigilances are the ``q_lookup`` reading's. With the paper's (ρ^1, 1, 0) only a node
        of action a can resonate (its action template must hold a at 1): LEARN's criteria, as
        §IV-A says. R = (1, 1) matches any reward template fully, so ρ^3 does not matter.
        """
        net = self.network
        if net.n_nodes == 0:
            return self.config.initial_q
        result = net.search_fields(
            (state_overlap, net.component(self._action_row(action)), net.template_norms(REWARD)),
            (state_norm, *self._q_norms),
            self._q_lookup_vigilances,
            _STATE_AND_ACTION,
        )
        return self._q_of(result.node)

    def _q_all(self, state_overlap: np.ndarray, state_norm: float) -> np.ndarray:
        """Q(s, a) of every action in one batched search: the rows share the state overlap."""
        net = self.network
        if self._compiled:  # the batched lookup observe_step makes for Q(s', ·), bit for bit
            alphas, gammas, sizes, _ = self._network_parameters
            weights, weight_norms, _, _ = net.node_arrays()
            return falcon_step.q_values_step(
                weights, weight_norms, net.n_nodes, alphas, gammas, sizes,
                self._step_floats, self._step_ints, state_overlap, state_norm,
            )[0]  # fmt: skip
        if net.n_nodes == 0:
            return np.full(self.n_actions, self.config.initial_q)
        nodes, _, _ = net.search_batch(
            (state_overlap, net.field_rows(ACTION), net.template_norms(REWARD)),
            (state_norm, *self._q_norms),
            self._q_lookup_vigilances,
            _STATE_AND_ACTION,
        )
        q = net.component(self._reward_row)[np.maximum(nodes, 0)]
        return np.where(nodes == UNCOMMITTED, self.config.initial_q, q)

    def _q_of(self, node: int) -> float:
        if node == UNCOMMITTED:
            return self.config.initial_q
        return float(self.network.component(self._reward_row)[node])

    def _action_row(self, action: int) -> int:
        return self.encoder.size + action

    def q_values(self, obs) -> np.ndarray:
        """Q(s, a) of every action, as the network reads them out (PERFORM-mode lookups)."""
        return self._q_values_of(obs).copy()  # the agent keeps its own for the step

    def _q_values_of(self, obs) -> np.ndarray:
        """:meth:`q_values` without the copy, for the agent's own reading (never written to)."""
        if self._compiled:
            return self._buffered_q_values(self._buffered_state(obs))
        _, state_norm, overlap = self._state(obs)
        return self._q_all(overlap, state_norm)

    def _direct_code_access(self, obs) -> int:
        """Direct Code Access: S, A = all ones, R = (1, 0); vigilance (ρ^1, ρ^2, ρ^3).

        Returns the resonating node, or ``UNCOMMITTED``.
        """
        net = self.network
        if net.n_nodes == 0:
            return UNCOMMITTED
        _, state_norm, state_overlap = self._state(obs)
        c = self.config
        return net.search_fields(
            (state_overlap, net.template_norms(ACTION), net.component(self._reward_row)),
            (state_norm, *self._dca_norms),
            (c.state_vigilance, c.perform_action_vigilance, self.perform_reward_vigilance),
            self._dca_fields,
        ).node

    def _best_action_of(self, node: int, deterministic: bool) -> int:
        """argmax of w_J^2, the activity readout with A = all ones; ties random unless told."""
        weights = self.network.field_rows(ACTION)[:, node]
        best = np.flatnonzero(weights == weights.max())
        if deterministic or best.size == 1:
            return int(best[0])
        return int(best[self.rng.integers(best.size)])

    # ------------------------------------------------------------------ acting

    def _explore(self, obs, mask: np.ndarray) -> int:
        """Algorithm 2 step 5, the exploration strategy: a random valid action.

        ``"knowledge_based"`` leaves out the valid actions the network already knows to fail:
        those whose Q(s, a) comes from a node of action a with Q below the initial Q, which an
        untried action gets. When every valid action is known to fail, all of them stay.
        """
        if self.config.exploration == "knowledge_based" and mask.any():
            not_failing = mask & (self._q_values_of(obs) >= self.config.initial_q)
            if not_failing.any():
                mask = not_failing
        return self.random_valid_action(mask)

    def _act(self, obs, info: dict | None = None) -> int:
        """ε-greedy action selection with Direct Code Access (Algorithm 2, steps 3-8)."""
        mask = action_mask_of(info, self.n_actions)
        # Checks the observation and buffers its overlaps, which observe() reuses.
        state = self._buffered_state(obs) if self._compiled else self._state(obs)
        if self.rng.random() < self._epsilon:
            self._count_step(exploited=False)
            return self._explore(obs, mask)
        if self.config.action_selection == "q_values":
            self._count_step(exploited=True)
            return self._best_q_action(obs, mask, deterministic=False)
        action = self._dca_action_compiled(state) if self._compiled else self._dca_action(obs)
        if action is not None and mask[action]:
            self._count_step(exploited=True)
            return action
        # No knowledge for this state, or it recommends an invalid move: explore.
        self._count_step(exploited=False)
        return self._explore(obs, mask)

    def _dca_action(self, obs) -> int | None:
        """The action of the node Direct Code Access finds (ties drawn at random), or None."""
        node = self._direct_code_access(obs)
        if node == UNCOMMITTED:
            return None
        return self._best_action_of(node, deterministic=False)

    def _dca_action_compiled(self, entry: list) -> int | None:
        """:meth:`_dca_action` with the search and the readout compiled, on a state's
        :meth:`_buffered_state` entry."""
        node, action, ties = self._dca_result(entry)
        if node == UNCOMMITTED:
            return None
        if ties > 1:
            return self._best_action_of(node, deterministic=False)
        return int(action)

    def _dca_result(self, entry: list) -> tuple[int, int, int]:
        """Direct Code Access on a buffered state: (node, best action, ties), kept in the entry.

        Where the last observe ran it on this very state (its s'), network and performing ρ^3,
        its result is taken instead of a search: the same search on the same arrays.
        """
        net = self.network
        vigilance = self.perform_reward_vigilance
        done = entry[6]
        if done is not None and done[0] == net.revision and done[1] == vigilance:
            return done[2], done[3], done[4]
        alphas, gammas, sizes, _ = self._network_parameters
        weights, weight_norms, _, _ = net.node_arrays()
        node, action, ties = falcon_step.act_step(
            weights,
            weight_norms,
            net.n_nodes,
            alphas,
            gammas,
            sizes,
            self._step_floats,
            self._step_ints,
            entry[2],
            entry[1],
            vigilance,
        )
        entry[6] = (net.revision, vigilance, node, action, ties)
        return node, action, ties

    def _predict(self, obs, info: dict | None = None, deterministic: bool = True) -> int:
        """The agent's action in ``obs`` from existing knowledge, learning nothing.

        ``deterministic=True``: the greedy action; ties go to the lowest action and, where
        Direct Code Access finds nothing valid, the valid action with the highest Q(s, a) is
        taken. ``deterministic=False``: the exploring policy of :meth:`act`, ε-greedy over the
        valid actions at the current ε (the exploration strategy with probability ε, else the
        greedy action with ties drawn at random, or the exploration strategy where knowledge
        recommends nothing valid), drawn from the agent's generator.
        """
        mask = action_mask_of(info, self.n_actions)
        if not deterministic and self.rng.random() < self._epsilon:
            return self._explore(obs, mask)
        if self.config.action_selection == "q_values":
            return self._best_q_action(obs, mask, deterministic)
        node = self._direct_code_access(obs)
        if node != UNCOMMITTED:
            action = self._best_action_of(node, deterministic)
            if mask[action]:
                return action
        if not deterministic:
            return self._explore(obs, mask)
        q = np.where(mask, self.q_values(obs), -np.inf) if mask.any() else self.q_values(obs)
        return int(np.argmax(q))

    # ------------------------------------------------------------------ learning

    def warn_without_polarity(self, message: str) -> None:
        """Warn ``message`` (a :class:`MissingPolarityWarning`) at the first learning step whose
        ``info`` gives no ``"polarity"``, and never again for this agent."""
        self._missing_polarity_message = message

    def _polarity(self, reward: float, success: bool, info: dict) -> int:
        polarity = info.get("polarity")
        if type(polarity) is int and (polarity == 0 or polarity == 1):  # the usual case
            return polarity
        if polarity is not None:
            if not isinstance(polarity, numbers.Real | np.bool_) or polarity not in (0, 1):
                raise ValueError(f"info['polarity'] must be 0, 1 or None, got {polarity!r}")
            return int(polarity)
        if self._missing_polarity_message is not None:
            message, self._missing_polarity_message = self._missing_polarity_message, None
            warnings.warn(message, MissingPolarityWarning, stacklevel=2)
        if self.config.polarity_rule == "td_error":
            return _FROM_TD_ERROR  # worked out from the TD error, in the step
        if self.config.polarity_rule == "advantage":
            return _FROM_ADVANTAGE
        return default_polarity(
            reward,
            self._previous_reward,
            success,
            first_step_polarity=self.config.first_step_polarity,
        )

    def _adapt_reward_vigilance(self, q: float, polarity: int) -> None:
        c = self.config
        if c.reward_vigilance_adaptation == "downward":
            self._reward_vigilance = downward_vigilance(
                self._reward_vigilance, q, c.adaptation_rate, c.lower_scale
            )
        elif c.reward_vigilance_adaptation == "bidirectional":
            self._reward_vigilance = bidirectional_vigilance(
                self._reward_vigilance, q, polarity, c.adaptation_rate, c.lower_scale, c.upper_scale
            )

    def observe(self, obs, action, reward, next_obs, terminated, truncated, info) -> None:
        """One learning step of Algorithm 2 (steps 9-11) with the FL-FALCON enhancements."""
        c = self.config
        net = self.network
        action = check_action(action, self.n_actions, self.action_start)
        reward = check_reward(reward)
        info = info_dict(info)
        success = outcome_of(info, terminated, truncated, reward) == SUCCESS
        polarity = self._polarity(reward, success, info)
        # The reward as (3) needs it: as it is, or mapped into [0, 1 - γ] (rules/reward_scaling).
        scaled = self.rewards.scaled(reward, net)
        self._follow_reward_map()
        # The value after a terminal step; read only when the step is one.
        terminal = 0.0
        if terminated:
            terminal = (
                bootstrap_value(0.0, True, success)
                if c.terminal_values == "outcome"
                else self.rewards.terminal_value
            )
        if c.epsilon_schedule == "steps":
            self._epsilon = max(self._epsilon - c.epsilon_decay, c.min_epsilon)
        self._steps_observed += 1
        if self._steps_observed == SEPARATION_CHECK_STEPS:
            self._warn_if_states_inseparable()
        if polarity == _FROM_ADVANTAGE:
            polarity = self._advantage_polarity(obs, next_obs, scaled, terminal, terminated, info)
        pair_key = self._load_qpolar_pair(obs, action)
        if self._compiled:
            self._observe_compiled(
                obs, action, reward, scaled, terminal, next_obs, bool(terminated), truncated,
                info, success, polarity,
            )  # fmt: skip
            self._store_qpolar_pair(pair_key)
            return

        # 1. Q(s, a) and max_a' Q(s', a'), the latter over the valid actions of s'. The network
        # does not change before LEARN, so s's encoding and overlaps hold until then.
        x, state_norm, state_overlap = self._state(obs)
        q = self._q_lookup(state_overlap, state_norm, action)
        if terminated:
            self.encoder.encode(next_obs)  # only checked: a terminal state is never looked up
            next_max = terminal
        else:
            mask = action_mask_of(info, self.n_actions)
            _, next_norm, next_overlap = self._state(next_obs)
            next_q = self._q_all(next_overlap, next_norm)
            next_max = float(next_q[mask].max() if mask.any() else next_q.max())

        # 2. Bounded Q-learning, (2)(3); or, with terminal_update = "assign", the terminal
        # value assigned outright (the pack's code), after the last reward where it is owed.
        td_error = temporal_difference_error(scaled, next_max, q, c.discount)
        if terminated and c.terminal_update == "assign":
            outcome = c.terminal_values == "outcome"
            q_new = assigned_terminal_q(scaled, next_max, c.discount, outcome)
        elif c.td_update == "bounded":
            q_new = bounded_q_update(q, td_error, c.td_learning_rate)
        else:
            q_new = mapped_q_update(q, td_error, c.td_learning_rate)
        if polarity < 0:  # polarity_rule "td_error", and the env gave none
            polarity = td_error_polarity(td_error)

        # 3. The Q estimate, moved by κ towards the polarized value (κ = 1: replaced by it).
        unpolarized = q_new
        if c.q_estimate == "qpolar":
            self.qpolar, q_new = qpolar_step(
                self.qpolar,
                q_new,
                polarity,
                c.polarity_margin,
                c.q_upper_bound,
                c.q_lower_bound,
                c.qpolar_update,
            )
        elif c.q_estimate == "certainty":
            q_all = self._q_all(state_overlap, state_norm)
            confidence = certainty(q_all, action, c.certainty_temperature)
            q_new = certainty_q(q_new, polarity, confidence, c.q_upper_bound)
        if c.q_estimate != "bounded":
            q_new = graded_polarization(unpolarized, q_new, c.polarization_strength)

        # 4. PolarizedQ: ρ^3 adapts from the estimate before this LEARN.
        if self._adaptive and c.adaptation_signal == "polarized":
            self._adapt_reward_vigilance(q_new, polarity)

        # 5. LEARN: S, one-hot A, R = (Q, 1 - Q); choice over all fields; (ρ^1, ρ^2, ρ^3).
        reward_vector = np.array([q_new, 1.0 - q_new])
        action_vector = np.zeros(self.n_actions)
        action_vector[action] = 1.0
        inputs = np.concatenate((x, action_vector, reward_vector))
        reward_overlap = np.minimum(net.component(self._reward_row), q_new)
        reward_overlap += np.minimum(net.component(self._reward_row + 1), 1.0 - q_new)
        learn_vigilance = commit_tolerant_vigilance(
            self._reward_vigilance, c.reward_commit_tolerance
        )
        resonance = net.learn_vector(
            inputs,
            (c.state_vigilance, c.learn_action_vigilance, learn_vigilance),
            _ALL_FIELDS,
            overlaps=(state_overlap, net.component(self._action_row(action)), reward_overlap),
        )
        if c.reward_field_update == "assign":  # the node holds the latest Q estimate
            net.assign_field(resonance.node, REWARD, reward_vector)
        self._after_learning(resonance.node, resonance.new_node)

        # 6. Confidence reinforcement of the node that learned.
        if (c.confidence_reinforcement == "always" or polarity == 1) and (
            c.reinforce_new_nodes or not resonance.new_node
        ):
            net.reinforce(resonance.node)
        if c.age_unit == "steps":
            net.grow_older()

        # 7. estQ: ρ^3 adapts from the learned Q(s, a), used from the next step on.
        if self._adaptive and c.adaptation_signal == "estimated":
            _, state_norm, state_overlap = self._state(obs)
            learned_q = self._q_lookup(state_overlap, state_norm, action)
            self._adapt_reward_vigilance(learned_q, polarity)

        self._store_qpolar_pair(pair_key)
        self._previous_reward = None if (terminated or truncated) else reward

    def _advantage_polarity(self, obs, next_obs, scaled, terminal, terminated, info) -> int:
        """``polarity_rule = "advantage"``: the step's TD target against V(s) = max_a Q(s, a)
        (:func:`~flfalcon.rules.polarity.advantage_polarity`), read before the step learns.

        Both paths work it out here, from the same lookups the step makes: Q(s', ·) over the
        valid actions of s' (or the terminal value) and Q(s, ·) over every action.
        """
        if terminated:
            next_max = terminal
        else:
            mask = action_mask_of(info, self.n_actions)
            next_q = self._q_values_of(next_obs)
            next_max = float(next_q[mask].max() if mask.any() else next_q.max())
        state_value = float(self._q_values_of(obs).max())
        return advantage_polarity(scaled, next_max, self.config.discount, state_value)

    def _load_qpolar_pair(self, obs, action: int):
        """With ``qpolar_scope = "state_action"``, make (s, a)'s Q_g, Q_b the running values
        this step reads; returns its key for :meth:`_store_qpolar_pair` (None otherwise)."""
        c = self.config
        if c.qpolar_scope != "state_action" or c.q_estimate != "qpolar":
            return None
        key = observation_key(obs)
        if key is None:  # a Tuple or Dict observation: its encoding identifies it
            key = self.encoder.encode(obs).tobytes()
        key = (key, action)
        self._good_q, self._bad_q = self._qpolar_table.get(
            key, (float(c.initial_good_q), float(c.initial_bad_q))
        )
        return key

    def _store_qpolar_pair(self, key) -> None:
        if key is not None:
            self._qpolar_table[key] = (self._good_q, self._bad_q)

    def _warn_if_states_inseparable(self) -> None:
        """Warn, once per agent, when the encoding clearly cannot tell states apart."""
        message = self.encoder.inseparable_states_message(
            self.network.n_nodes, self.n_actions, self._steps_observed
        )
        if message is not None:
            warnings.warn(message, RuntimeWarning, stacklevel=3)

    def _observe_compiled(
        self, obs, action, reward, scaled, terminal, next_obs, terminated, truncated, info,
        success, polarity,
    ) -> None:  # fmt: skip
        """Steps 1-7 of :meth:`observe` in one compiled call (:mod:`falcon_step`).

        Takes the checked action, reward (as given and as (3) uses it), the terminal value,
        outcome and polarity (-1: from the TD error); the action mask of s' and C(s, a) of
        Certainty-Q are worked out here, in Python, first.
        """
        c = self.config
        net = self.network
        net.ensure_room()  # a commit inside the compiled step needs no reallocation
        state = self._buffered_state(obs)
        if terminated:
            self.encoder.encode(next_obs)  # only checked: a terminal state is never looked up
            following, fresh, mask = state, False, self._all_valid
        else:
            mask = action_mask_of(info, self.n_actions)
            following = self._buffered_state(next_obs, compute=False)
            fresh = following[3] != net.revision
        certainty_value = 0.0
        if c.q_estimate == "certainty":
            # C(s, a) stays in numpy (see falcon_step); the network has not changed yet.
            q_all = self._buffered_q_values(state)
            certainty_value = certainty(q_all, action, c.certainty_temperature)
        # Q(s, a), where act (exploring) or Certainty-Q read Q(s, ·) from this very network;
        # NaN lets the compiled step look it up.
        known_q = state[4][action] if state[5] == (net.revision, c.initial_q) else np.nan
        alphas, gammas, sizes, rates = self._network_parameters
        weights, weight_norms, confidence, age = net.node_arrays()
        n, _, _, good, bad, reward_vigilance, *next_dca, next_q, next_q_holds = (
            falcon_step.observe_step(
                weights,
                weight_norms,
                confidence,
                age,
                net.n_nodes,
                rates,
                alphas,
                gammas,
                sizes,
                self._step_floats,
                self._step_ints,
                state[0],
                state[1],
                state[2],
                following[0],
                following[1],
                following[2],
                fresh,
                mask,
                action,
                scaled,
                terminal,
                polarity,
                terminated,
                certainty_value,
                known_q,
                self._good_q,
                self._bad_q,
                self._reward_vigilance,
                self._dca_next,
                self._perform_vigilance,
            )
        )
        revision = net.adopt_compiled_changes(n)
        self._good_q, self._bad_q = good, bad  # unchanged unless QPolar is in force
        self._reward_vigilance = reward_vigilance
        state[3] = revision  # the step patched both buffers
        if not terminated:
            following[3] = revision
            if self._dca_next:  # the next act's Direct Code Access on s', already done
                following[6] = (revision, self.perform_reward_vigilance, *next_dca)
            if next_q_holds:  # Q(s', ·) on the network as it now is (see _buffered_q_values)
                following[4] = next_q
                following[5] = (revision, c.initial_q)
        self._previous_reward = None if (terminated or truncated) else reward

    def end_trial(self) -> None:
        """After a trial: ε decays, nodes age and lose confidence, and weak old nodes go."""
        c = self.config
        if c.epsilon_schedule == "trials":
            self._epsilon = max(self._epsilon - c.epsilon_decay, c.min_epsilon)
        self.network.decay_confidence()
        if c.age_unit == "trials":
            self.network.grow_older()
        if c.pruning and self.network.prune().size:
            self._cache.clear()
        self._previous_reward = None
        super().end_trial()

    def _model_entries(self) -> tuple[str, dict, dict[str, np.ndarray]]:
        """What the model file holds beyond every agent's entries: the network's nodes.

        The running values of ``qpolar_scope = "state_action"`` are not in it: saving an agent
        that holds some warns, since a loaded agent starts them afresh.
        """
        if self._qpolar_table:
            warnings.warn(
                f"the model file keeps the agent's nodes but not its {len(self._qpolar_table)} "
                "per-(state, action) running values of qpolar_scope='state_action': a loaded "
                "agent starts them afresh from initial_good_q and initial_bad_q, so its training "
                "goes on differently from this agent's",
                RuntimeWarning,
                stacklevel=3,
            )
        entries = {
            "config": self.config.to_dict(),
            "one_hot_groups": [list(g) for g in self.one_hot_groups],
            "observation_labels": (
                list(self.observation_labels) if self.observation_labels is not None else None
            ),
            "epsilon": self.epsilon,
            "reward_vigilance": self.reward_vigilance,
            "qpolar": [self.qpolar.good, self.qpolar.bad],
            "running_bounds": self.encoder.bounds_state(),
            "observed_reward_range": self.rewards.state(),
        }
        return "falcon", entries, self.network.get_state()

    # ------------------------------------------------------------------ any environment

    def _follow_reward_map(self) -> None:
        """With ``initial_q_rule="zero_return"``: initial_q is the mapped value of return 0.

        An observed reward range widens as rewards come, and the value of a return of 0 moves
        with it; the compiled step reads initial_q from its parameter vector, kept in step.
        """
        if self.config.initial_q_rule == "zero_return":
            value = self.rewards.terminal_value
            if value != self.config.initial_q:
                self.config.initial_q = value
                if self._compiled:
                    self._step_floats[falcon_step.F_INITIAL_Q] = value

    def _best_q_action(self, obs, mask: np.ndarray, deterministic: bool) -> int:
        """The valid action of highest Q(s, a) (:meth:`q_values`); ties random unless told.

        With the paper's lookup an action never learned at s reads ``initial_q``, so an
        optimistic initial value sends the agent to try it.
        """
        q = self._q_values_of(obs)
        if mask.any():
            q = np.where(mask, q, -np.inf)
        best = np.flatnonzero(q == q.max())
        if deterministic or best.size == 1:
            return int(best[0])
        return int(best[self.rng.integers(best.size)])

    # ------------------------------------------------------------------ reading the network

    def rules(self) -> list[Rule]:
        """The committed nodes as IF-THEN rules: state intervals -> action, with its Q value
        in [0, 1] and as a return in the environment's units (:class:`Rule`).

        A continuous component whose interval covers its whole range, and a one-hot group the
        node has generalised over (all zeros), are left out: the rule does not depend on them.
        """
        net = self.network
        templates = net.templates()
        mapping, discount = self.rewards.mapping, self.config.discount
        rules = []
        for j in range(net.n_nodes):
            conditions = self.encoder.conditions(templates[j, : self.encoder.size])
            q = float(templates[j, self._reward_row])
            rules.append(
                Rule(
                    conditions=tuple(conditions),
                    action=self._best_action_of(j, deterministic=True),
                    q_value=q,
                    confidence=float(net.confidence[j]),
                    q_return=q if mapping is None else unscaled_value(q, mapping, discount),
                )
            )
        return rules
