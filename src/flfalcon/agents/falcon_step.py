"""The compiled FALCON step: all of ``observe``, and the next ``act``'s search, in one call.

At the sizes a trained agent reaches (a few hundred nodes) a step's arithmetic takes a few µs;
the rest was Python bookkeeping and the fixed cost of four or five separate kernel calls. Here
one compiled call does what :meth:`FalconAgent.observe` does after its input checks:

1. Q(s, a) and the batched Q(s', ·) lookups (the s' overlap pass too, when it is not cached);
2. bounded Q-learning (2)(3), or its plain form for mapped rewards, or the terminal assignment;
   the polarity from the TD error where that rule is in force;
3. QPolar (4) or Certainty-Q (5); C(s, a) itself comes in from Python, see below;
4. the PolarizedQ adaptation of ρ^3, (6) or BiReward;
5. LEARN: the search, then the template update (1) or (7), the overwrite or the commit, and
   with ``reward_field_update = "assign"`` the reward field set to (Q, 1 - Q);
6. the confidence reinforcement, the step's ageing, and the patch of the cached overlaps;
7. the estQ lookup and adaptation;
8. Direct Code Access on s' for the act that follows, which takes it while the network and the
   performing ρ^3 are unchanged (``act_step`` runs the same search where they are not).

The value rules are not copied here: the kernel calls the functions of :mod:`flfalcon.rules`
and :mod:`flfalcon.art.equations` themselves, which :func:`~flfalcon.art.kernels.jitable` has
registered with numba, and the searches are :func:`flfalcon.art.kernels.search_rows`. Every
operation happens in the order the Python path does it, without fast-math, so the two paths give
identical networks; ``tests/test_compiled_step.py`` runs both on whole training runs.

C(s, a) of eq. (5) is a softmax, and numpy's ``exp`` differs from the C library's in the last bit
for some inputs on some CPUs: Python computes it with :func:`~flfalcon.rules.certainty` and
passes it in. Everything the agent checks or derives from the env's values (the reward and its
map, the polarity, the terminal value, the action mask of s') is done in Python before the call
too.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from flfalcon.art import kernels
from flfalcon.art.equations import (
    bidirectional_template_learning_scalar,
    choice_term,
    left_to_right_sum,
    reinforced_confidence,
    standard_template_learning_scalar,
)
from flfalcon.rules.bounded_q import (
    assigned_terminal_q,
    bounded_q_update_scalar,
    temporal_difference_error_scalar,
)
from flfalcon.rules.certainty import certainty_q_scalar
from flfalcon.rules.polarity import td_error_polarity
from flfalcon.rules.polarization import graded_polarization, qpolar_values
from flfalcon.rules.reward_scaling import mapped_q_update
from flfalcon.rules.reward_vigilance import (
    bidirectional_vigilance_scalar,
    commit_tolerant_vigilance,
    downward_vigilance_scalar,
)

AVAILABLE = kernels.AVAILABLE

# NOTE on compile time: numba types a literal argument (False, 0) of a call to another compiled
# function as a literal, and compiles that function again for it. search_rows takes seconds to
# compile, so every call here passes run-time values (n < 0 for False, ip[I_STATE_START] for 0):
# one specialization serves the Python calls and these alike, and the on-disk cache holds it.

# Slots of the float parameter vector.
(
    F_STATE_VIGILANCE,
    F_LEARN_ACTION_VIGILANCE,
    F_Q_VIGILANCE_1,
    F_Q_VIGILANCE_2,
    F_Q_VIGILANCE_3,
    F_INITIAL_Q,
    F_DISCOUNT,
    F_TD_RATE,
    F_MARGIN,
    F_UPPER_BOUND,
    F_LOWER_BOUND,
    F_ADAPTATION_RATE,
    F_LOWER_SCALE,
    F_UPPER_SCALE,
    F_MATCH_TRACKING,
    F_REINFORCEMENT_RATE,
    F_INITIAL_CONFIDENCE,
    F_PERFORM_ACTION_VIGILANCE,
    F_POLARIZATION_STRENGTH,  # κ of graded_polarization
    F_COMMIT_TOLERANCE,  # τ of commit_tolerant_vigilance
    N_FLOAT_PARAMETERS,
) = range(21)

# Slots of the integer parameter vector.
(
    I_STATE_SIZE,
    I_N_ACTIONS,
    I_BIDIRECTIONAL_LEARNING,
    I_OVERWRITE_ON_PERFECT_MISMATCH,
    I_Q_ESTIMATE,  # 0 bounded, 1 qpolar, 2 certainty
    I_ADAPTATION,  # 0 none, 1 downward, 2 bidirectional
    I_ESTIMATED_SIGNAL,
    I_QPOLAR_POLARITY_ONLY,
    I_TERMINAL_ASSIGN,  # 0 bootstrap; assign: 1 with outcome values, 2 with no further reward
    I_REINFORCE_ALWAYS,
    I_REINFORCE_NEW_NODES,
    I_AGE_IN_STEPS,
    I_DCA_STATE_ONLY,
    I_STATE_START,  # 0: the state field's first template row
    I_PLAIN_TD,  # td_update "plain": Q + α TD, for mapped rewards
    I_ASSIGN_REWARD_FIELD,  # reward_field_update "assign"
    N_INT_PARAMETERS,
) = range(17)

Q_ESTIMATE_CODES = {"bounded": 0, "qpolar": 1, "certainty": 2}
TERMINAL_ASSIGN_OUTCOME, TERMINAL_ASSIGN_TARGET = 1, 2
ADAPTATION_CODES = {"none": 0, "downward": 1, "bidirectional": 2}

STATE, ACTION, REWARD = 0, 1, 2


def parameter_vectors(config, network) -> tuple[np.ndarray, np.ndarray]:
    """The float and integer parameter vectors of one agent, in the slots above."""
    c = config
    floats = np.empty(N_FLOAT_PARAMETERS)
    floats[F_STATE_VIGILANCE] = c.state_vigilance
    floats[F_LEARN_ACTION_VIGILANCE] = c.learn_action_vigilance
    floats[F_Q_VIGILANCE_1 : F_Q_VIGILANCE_3 + 1] = c.q_lookup_vigilances()
    floats[F_INITIAL_Q] = c.initial_q
    floats[F_DISCOUNT] = c.discount
    floats[F_TD_RATE] = c.td_learning_rate
    floats[F_MARGIN] = c.polarity_margin
    floats[F_UPPER_BOUND] = c.q_upper_bound
    floats[F_LOWER_BOUND] = c.q_lower_bound
    floats[F_ADAPTATION_RATE] = c.adaptation_rate
    floats[F_LOWER_SCALE] = c.lower_scale
    floats[F_UPPER_SCALE] = c.upper_scale
    floats[F_MATCH_TRACKING] = network.match_tracking_step
    floats[F_REINFORCEMENT_RATE] = network.confidence_reinforcement_rate
    floats[F_INITIAL_CONFIDENCE] = network.initial_confidence
    floats[F_PERFORM_ACTION_VIGILANCE] = c.perform_action_vigilance
    floats[F_POLARIZATION_STRENGTH] = c.polarization_strength
    floats[F_COMMIT_TOLERANCE] = c.reward_commit_tolerance
    ints = np.zeros(N_INT_PARAMETERS, dtype=np.int64)
    ints[I_STATE_SIZE] = network.field_sizes[STATE]
    ints[I_N_ACTIONS] = network.field_sizes[ACTION]
    ints[I_BIDIRECTIONAL_LEARNING] = network.learning_rule == "bidirectional"
    ints[I_OVERWRITE_ON_PERFECT_MISMATCH] = network.overwrite_on_perfect_mismatch
    ints[I_Q_ESTIMATE] = Q_ESTIMATE_CODES[c.q_estimate]
    ints[I_ADAPTATION] = ADAPTATION_CODES[c.reward_vigilance_adaptation]
    ints[I_ESTIMATED_SIGNAL] = c.adaptation_signal == "estimated"
    ints[I_QPOLAR_POLARITY_ONLY] = c.qpolar_update == "polarity"
    if c.terminal_update == "assign":
        outcome = c.terminal_values == "outcome"
        ints[I_TERMINAL_ASSIGN] = TERMINAL_ASSIGN_OUTCOME if outcome else TERMINAL_ASSIGN_TARGET
    ints[I_REINFORCE_ALWAYS] = c.confidence_reinforcement == "always"
    ints[I_REINFORCE_NEW_NODES] = c.reinforce_new_nodes
    ints[I_AGE_IN_STEPS] = c.age_unit == "steps"
    ints[I_DCA_STATE_ONLY] = c.dca_choice_fields == "state"
    ints[I_PLAIN_TD] = c.td_update == "plain"
    ints[I_ASSIGN_REWARD_FIELD] = c.reward_field_update == "assign"
    return floats, ints


@kernels.jitable
def _q_lookup_fields(fp, norm):
    """The Q(s, a) lookup's fields, for :func:`_q_node` and ``q_values_step``: input norms of
    S, one-hot A and R = (1, 1) (|s|, 1, 2), the lookup's vigilances, choice over S and A."""
    return (
        kernels.floats3(norm, 1.0, 2.0),
        kernels.floats3(fp[F_Q_VIGILANCE_1], fp[F_Q_VIGILANCE_2], fp[F_Q_VIGILANCE_3]),
        kernels.flags3(True, True, False),
    )


@kernels.jitable
def _q_node(weights, weight_norms, n, alphas, gammas, sizes, fp, ip, overlap, norm, action):
    """Q(s, a)'s resonating node: S, one-hot A, R = (1, 1); choice over S and A."""
    state_size = ip[I_STATE_SIZE]
    off = n < 0  # a run-time False: a literal would compile another search_rows (see NOTE)
    stacked = kernels.field_stack(1, n)
    # R = (1, 1) overlaps |w^3| fully; the search reads it only where ρ^3 > 0 (the paper's
    # lookup has ρ^3 = 0).
    reward_read = fp[F_Q_VIGILANCE_3] > 0.0
    for j in range(n):
        stacked[0, 0, j] = overlap[j]
        stacked[1, 0, j] = weights[state_size + action, j]
        if reward_read:
            stacked[2, 0, j] = weight_norms[REWARD, j]
    input_norms, vigilances, in_choice = _q_lookup_fields(fp, norm)
    nodes, _, _, _ = kernels.search_rows(
        stacked,
        weight_norms,
        input_norms,
        vigilances,
        in_choice,
        alphas,
        gammas,
        sizes,
        fp[F_MATCH_TRACKING],
        off,
        off,
    )
    return nodes[0]


@kernels.jitable
def _q_value(weights, node, fp, ip):
    if node < 0:
        return fp[F_INITIAL_Q]
    return weights[ip[I_STATE_SIZE] + ip[I_N_ACTIONS], node]


@kernels.jitable
def _lookup_choice(state_overlap, state_norm, action_value, action_norm, alphas, gammas):
    """A node's choice in one row of the ``q_values_step`` lookup, summed as ``search_rows``
    sums it: 0.0 + the state term, then the term of the row's action template value."""
    state_term = 0.0 + choice_term(state_overlap, state_norm, alphas[0], gammas[0])
    return state_term + choice_term(action_value, action_norm, alphas[1], gammas[1])


@kernels.jitable
def _q_rows_unchanged(
    weights, weight_norms, alphas, gammas, fp, ip, overlap, norm, nodes, none_could, node, before
):
    """Whether every row of a ``q_values_step`` lookup made before LEARN finds the same node after.

    LEARN changed node J = ``node`` and no other. ``before`` holds what J was before it (its
    state overlap, |w_J^1|, |w_J^2|, then its action template), and is empty where LEARN added
    J; ``overlap`` is the state overlap after LEARN, ``norm`` the state's |x|. A row's search
    (Algorithm 1) tries the untried nodes by falling choice, ties by index, and resonates with
    the first that passes at the vigilance the nodes before it raised: its target t.

    - Where t is not J and J comes after t both before LEARN and after it, the row tries the
      same nodes and reads the same of them, so it ends at t again, with t's unchanged Q.
    - Where no node could resonate even at the row's own vigilance (``none_could``), every
      other node still cannot; the row still finds none if J cannot either: J's action template
      fails ρ^2 (the action's |x| is 1, so its match is the template value itself), or J's
      state match m = |x ∧ w_J| / |x| falls short of ρ^1.

    Any other row is not vouched for.
    """
    state_size = ip[I_STATE_SIZE]
    action_vigilance = fp[F_Q_VIGILANCE_2]
    for b in range(nodes.size):
        target = nodes[b]
        row = state_size + b
        if target < 0:
            if not none_could[b]:
                return False
            action_fails = action_vigilance > 0.0 and weights[row, node] < action_vigilance
            state_fails = norm > 0.0 and overlap[node] / norm < fp[F_Q_VIGILANCE_1]
            if not (action_fails or state_fails):
                return False
            continue
        if target == node:
            return False
        bar = _lookup_choice(
            overlap[target],
            weight_norms[0, target],
            weights[row, target],
            weight_norms[1, target],
            alphas,
            gammas,
        )
        after = _lookup_choice(
            overlap[node], weight_norms[0, node], weights[row, node], weight_norms[1, node],
            alphas, gammas,
        )  # fmt: skip
        if after > bar or (after == bar and node < target):
            return False
        if before.size:
            earlier = _lookup_choice(before[0], before[1], before[3 + b], before[2], alphas, gammas)
            if earlier > bar or (earlier == bar and node < target):
                return False
    return True


@kernels.jitable
def _masked_max(q, mask):
    """max over the valid actions (all, when none is valid) of q."""
    any_valid = False
    for a in range(q.size):
        any_valid = any_valid or mask[a]
    best = -np.inf
    for a in range(q.size):
        if (mask[a] or not any_valid) and q[a] > best:
            best = q[a]
    return best


@kernels.jitable
def _adapt(vigilance, q, polarity, fp, ip):
    if ip[I_ADAPTATION] == 1:
        return downward_vigilance_scalar(vigilance, q, fp[F_ADAPTATION_RATE], fp[F_LOWER_SCALE])
    if ip[I_ADAPTATION] == 2:
        return bidirectional_vigilance_scalar(
            vigilance,
            q,
            polarity,
            fp[F_ADAPTATION_RATE],
            fp[F_LOWER_SCALE],
            fp[F_UPPER_SCALE],
        )
    return vigilance


@kernels.jitable
def _field_norms_into(column, sizes_int, out_column):
    """|w^k| of one template column, each field summed left to right (as ``norm`` sums)."""
    start = 0
    for k in range(sizes_int.size):
        out_column[k] = left_to_right_sum(column, start, start + sizes_int[k])
        start += sizes_int[k]


def _build(digest):
    """The step kernels; ``digest`` (of every compiled function they call) keys numba's cache.

    numba's cache checks the file of the kernel only. The kernels close over the digest of the
    functions they call from other modules, and numba hashes closure values into its cache key,
    so a change to any of those functions compiles the kernels afresh.
    """

    def q_values(weights, weight_norms, n, alphas, gammas, sizes, fp, ip, overlap, norm):
        """Q(s, a) of every action, in one batched search whose rows share the state overlap;
        returns (Q, each row's node, -1 for none; whether no node could resonate in the row).

        The agent's ``_q_all`` reads Q(s, ·) so, and observe_step Q(s', ·). The body is here,
        not in a jitable of its own that this calls: numba optimizes every compiled library
        again with all it links in, so each level of calls around the search adds a second or
        so to the first compile (see docs/benchmarks.md).
        """
        _ = digest
        n_actions = ip[I_N_ACTIONS]
        state_size = ip[I_STATE_SIZE]
        q = kernels.floats(n_actions)
        if n == 0:
            nodes = kernels.integers(n_actions)
            none_could = kernels.flags(n_actions)
            for a in range(n_actions):
                q[a] = fp[F_INITIAL_Q]
                nodes[a] = -1
                none_could[a] = True
            return q, nodes, none_could
        stacked = kernels.field_stack(n_actions, n)
        for j in range(n):
            stacked[0, 0, j] = overlap[j]  # the rows share it (the other rows' copies are unread)
        reward_read = fp[F_Q_VIGILANCE_3] > 0.0  # as in _q_node
        for a in range(n_actions):
            for j in range(n):
                stacked[1, a, j] = weights[state_size + a, j]
            if reward_read:
                for j in range(n):
                    stacked[2, a, j] = weight_norms[REWARD, j]
        input_norms, vigilances, in_choice = _q_lookup_fields(fp, norm)
        nodes, _, _, none_could = kernels.search_rows(
            stacked,
            weight_norms,
            input_norms,
            vigilances,
            in_choice,
            alphas,
            gammas,
            sizes,
            fp[F_MATCH_TRACKING],
            n < 0,  # False, at run time (see NOTE)
            n_actions > 1,
        )
        for a in range(n_actions):
            q[a] = _q_value(weights, nodes[a], fp, ip)
        return q, nodes, none_could

    def observe_step(
        weights,
        weight_norms,
        confidence,
        age,
        n,
        column_rates,
        alphas,
        gammas,
        sizes,
        fp,
        ip,
        x,
        state_norm,
        state_overlap,
        next_x,
        next_norm,
        next_overlap,
        next_fresh,
        next_mask,
        action,
        reward,
        terminal_value,
        polarity,
        terminated,
        certainty_value,
        known_q,
        good,
        bad,
        reward_vigilance,
        next_dca,
        perform_vigilance,
    ):
        """One learning step; returns (n, node, new node, Q_g, Q_b, ρ^3) after it, the
        Direct Code Access result (node, best action, ties) on s' (see ``next_dca``), and
        Q(s', ·) as step 1 read it with whether it still holds (:func:`_q_rows_unchanged`).

        ``known_q`` is Q(s, a) where the caller has read it from this very network (its
        batched Q(s, ·) lookup finds the same node), NaN otherwise.

        ``reward`` is the reward (3) uses (mapped, where a map is in force), ``terminal_value``
        the value after a terminal step, and ``polarity`` -1 where it comes from the TD error.

        ``state_overlap`` and ``next_overlap`` are capacity-long buffers, exact for the first n
        nodes (``next_overlap`` once computed here when ``next_fresh``); both come back exact for
        the nodes after the step. The arrays must have room for one more node.

        With ``next_dca`` and a non-terminal step, Direct Code Access runs on s' once the
        network is final, with the reward vigilance of performing ``perform_vigilance`` (NaN:
        the ρ^3 this step adapted): the act that follows on s' reads it instead of a call of
        its own, which saves that call's fixed cost. Otherwise it returns (-1, -1, 0).
        """
        _ = digest  # part of the cache key, see _build
        state_size = ip[I_STATE_SIZE]
        n_actions = ip[I_N_ACTIONS]
        reward_row = state_size + n_actions

        # 1. Q(s, a) and max_a' Q(s', a').
        next_q = kernels.floats(0)
        next_nodes = kernels.integers(0)
        next_none_could = kernels.flags(0)
        q = fp[F_INITIAL_Q]
        if known_q == known_q:  # not NaN
            q = known_q
        elif n > 0:
            node = _q_node(
                weights,
                weight_norms,
                n,
                alphas,
                gammas,
                sizes,
                fp,
                ip,
                state_overlap,
                state_norm,
                action,
            )
            q = _q_value(weights, node, fp, ip)
        if terminated:
            next_max = terminal_value
        else:
            if next_fresh:
                kernels.field_overlap_into(
                    weights, ip[I_STATE_START], state_size, n, next_x, next_overlap
                )
            # The module's compiled q_values_step (a global, resolved when this compiles): one
            # compiled lookup serves both, and a closure over it would defeat numba's cache.
            next_q, next_nodes, next_none_could = q_values_step(
                weights, weight_norms, n, alphas, gammas, sizes, fp, ip, next_overlap, next_norm
            )
            next_max = _masked_max(next_q, next_mask)

        # 2. Bounded Q-learning, or the terminal value assigned.
        td_error = temporal_difference_error_scalar(reward, next_max, q, fp[F_DISCOUNT])
        if terminated and ip[I_TERMINAL_ASSIGN]:
            outcome = ip[I_TERMINAL_ASSIGN] == TERMINAL_ASSIGN_OUTCOME
            q_new = assigned_terminal_q(reward, next_max, fp[F_DISCOUNT], outcome)
        elif ip[I_PLAIN_TD]:
            q_new = mapped_q_update(q, td_error, fp[F_TD_RATE])
        else:
            q_new = bounded_q_update_scalar(q, td_error, fp[F_TD_RATE])
        if polarity < 0:
            polarity = td_error_polarity(td_error)

        # 3. The Q estimate, moved by κ towards the polarized value (κ = 1: replaced by it).
        unpolarized = q_new
        if ip[I_Q_ESTIMATE] == 1:
            good, bad, q_new = qpolar_values(
                good,
                bad,
                q_new,
                polarity,
                fp[F_MARGIN],
                fp[F_UPPER_BOUND],
                fp[F_LOWER_BOUND],
                ip[I_QPOLAR_POLARITY_ONLY] != 0,
            )
        elif ip[I_Q_ESTIMATE] == 2:
            q_new = certainty_q_scalar(q_new, polarity, certainty_value, fp[F_UPPER_BOUND])
        if ip[I_Q_ESTIMATE] != 0:
            q_new = graded_polarization(unpolarized, q_new, fp[F_POLARIZATION_STRENGTH])

        # 4. PolarizedQ: ρ^3 adapts from the estimate before this LEARN.
        if not ip[I_ESTIMATED_SIGNAL]:
            reward_vigilance = _adapt(reward_vigilance, q_new, polarity, fp, ip)

        # 5. LEARN: S, one-hot A, R = (Q, 1 - Q); choice over all fields; (ρ^1, ρ^2, ρ^3).
        size = weights.shape[0]
        inputs = kernels.floats(size)
        for i in range(state_size):
            inputs[i] = x[i]
        for a in range(n_actions):
            inputs[state_size + a] = 0.0
        inputs[state_size + action] = 1.0
        inputs[reward_row] = q_new
        inputs[reward_row + 1] = 1.0 - q_new
        sizes_int = kernels.integers3(state_size, n_actions, 2)
        input_norms = kernels.floats(3)
        _field_norms_into(inputs, sizes_int, input_norms)
        node = -1
        perfect_mismatch = False
        if n > 0:
            stacked = kernels.field_stack(1, n)
            for j in range(n):
                stacked[0, 0, j] = state_overlap[j]
                stacked[1, 0, j] = weights[state_size + action, j]
                reward_overlap = min(weights[reward_row, j], q_new)
                reward_overlap += min(weights[reward_row + 1, j], 1.0 - q_new)
                stacked[2, 0, j] = reward_overlap
            vigilances = kernels.floats3(
                fp[F_STATE_VIGILANCE],
                fp[F_LEARN_ACTION_VIGILANCE],
                commit_tolerant_vigilance(reward_vigilance, fp[F_COMMIT_TOLERANCE]),
            )
            in_choice = kernels.flags3(True, True, True)
            nodes, _, mismatches, _ = kernels.search_rows(
                stacked,
                weight_norms,
                input_norms,
                vigilances,
                in_choice,
                alphas,
                gammas,
                sizes,
                fp[F_MATCH_TRACKING],
                ip[I_OVERWRITE_ON_PERFECT_MISMATCH] != 0,
                n < 0,  # False, at run time (see NOTE)
            )
            node = nodes[0]
            perfect_mismatch = mismatches[0]
        new_node = node < 0
        # What node J was before LEARN changes it, for the Q(s', ·) check of step 9.
        before = kernels.floats(0)
        if not new_node and not terminated:
            before = kernels.floats(3 + n_actions)
            before[0] = next_overlap[node]
            before[1] = weight_norms[0, node]
            before[2] = weight_norms[1, node]
            for a in range(n_actions):
                before[3 + a] = weights[state_size + a, node]
        if new_node:
            node = n
            for i in range(size):
                weights[i, node] = inputs[i]
            for k in range(3):
                weight_norms[k, node] = input_norms[k]
            confidence[node] = fp[F_INITIAL_CONFIDENCE]
            age[node] = 0
            n += 1
        elif perfect_mismatch:
            for i in range(size):
                weights[i, node] = inputs[i]
            for k in range(3):
                weight_norms[k, node] = input_norms[k]
        else:
            bidirectional = ip[I_BIDIRECTIONAL_LEARNING] != 0
            for i in range(size):
                if bidirectional:
                    weights[i, node] = bidirectional_template_learning_scalar(
                        inputs[i], weights[i, node], column_rates[i]
                    )
                else:
                    weights[i, node] = standard_template_learning_scalar(
                        inputs[i], weights[i, node], column_rates[i]
                    )
            if ip[I_ASSIGN_REWARD_FIELD]:
                weights[reward_row, node] = q_new
                weights[reward_row + 1, node] = 1.0 - q_new
            column = kernels.floats(size)
            for i in range(size):
                column[i] = weights[i, node]
            norms = kernels.floats(3)
            _field_norms_into(column, sizes_int, norms)
            for k in range(3):
                weight_norms[k, node] = norms[k]
        # The cached overlaps of s and s' stay exact.
        start = ip[I_STATE_START]
        state_overlap[node] = kernels.node_field_overlap(weights, start, state_size, node, x)
        if not terminated:
            next_overlap[node] = kernels.node_field_overlap(
                weights, start, state_size, node, next_x
            )

        # 6. Confidence reinforcement of the node that learned, and the step's ageing.
        if (ip[I_REINFORCE_ALWAYS] or polarity == 1) and (
            ip[I_REINFORCE_NEW_NODES] or not new_node
        ):
            confidence[node] = reinforced_confidence(confidence[node], fp[F_REINFORCEMENT_RATE])
        if ip[I_AGE_IN_STEPS]:
            for j in range(n):
                age[j] += 1

        # 7. estQ: ρ^3 adapts from the learned Q(s, a), used from the next step on.
        if ip[I_ESTIMATED_SIGNAL] and ip[I_ADAPTATION] != 0:
            learned = _q_node(
                weights,
                weight_norms,
                n,
                alphas,
                gammas,
                sizes,
                fp,
                ip,
                state_overlap,
                state_norm,
                action,
            )
            reward_vigilance = _adapt(
                reward_vigilance, _q_value(weights, learned, fp, ip), polarity, fp, ip
            )

        # 8. Direct Code Access on s' for the next act, on the network as it is now.
        dca_node, dca_best, dca_ties = -1, -1, 0
        if next_dca and not terminated:
            vigilance = perform_vigilance
            if vigilance != vigilance:  # NaN: performing uses the adapted ρ^3
                vigilance = reward_vigilance
            # The module's compiled act_step, a global as q_values_step is.
            dca_node, dca_best, dca_ties = act_step(
                weights,
                weight_norms,
                n,
                alphas,
                gammas,
                sizes,
                fp,
                ip,
                next_overlap,
                next_norm,
                vigilance,
            )
        # 9. Q(s', ·) as step 1 read it, where LEARN cannot have changed a row of it: then the
        # next act's exploration and the next observe's Q(s', a') read it instead of a lookup.
        next_q_holds = False
        if not terminated and next_nodes.size:
            next_q_holds = _q_rows_unchanged(
                weights, weight_norms, alphas, gammas, fp, ip, next_overlap, next_norm,
                next_nodes, next_none_could, node, before,
            )  # fmt: skip
        return (
            n,
            node,
            new_node,
            good,
            bad,
            reward_vigilance,
            dca_node,
            dca_best,
            dca_ties,
            next_q,
            next_q_holds,
        )

    def direct_code_access(
        weights,
        weight_norms,
        n,
        alphas,
        gammas,
        sizes,
        fp,
        ip,
        state_overlap,
        state_norm,
        vigilance,
    ):
        """Direct Code Access: S, A = all ones, R = (1, 0); returns (node, best action, ties).

        The best action is the first maximum of w_J^2; ``ties`` counts the actions sharing it
        (the caller draws among them). Node -1 (none resonated) gives action -1. ``vigilance``
        is the reward vigilance of performing. The agent's act calls it on s, observe_step on
        s'; the body is here for the reason :func:`q_values` gives.
        """
        _ = digest
        if n == 0:
            return -1, -1, 0
        state_size = ip[I_STATE_SIZE]
        n_actions = ip[I_N_ACTIONS]
        reward_row = state_size + n_actions
        stacked = kernels.field_stack(1, n)
        for j in range(n):
            stacked[0, 0, j] = state_overlap[j]
            stacked[1, 0, j] = weight_norms[ACTION, j]
            stacked[2, 0, j] = weights[reward_row, j]
        input_norms = kernels.floats3(state_norm, float(n_actions), 1.0)
        vigilances = kernels.floats3(
            fp[F_STATE_VIGILANCE], fp[F_PERFORM_ACTION_VIGILANCE], vigilance
        )
        state_only = ip[I_DCA_STATE_ONLY] != 0
        in_choice = kernels.flags3(True, not state_only, not state_only)
        nodes, _, _, _ = kernels.search_rows(
            stacked,
            weight_norms,
            input_norms,
            vigilances,
            in_choice,
            alphas,
            gammas,
            sizes,
            fp[F_MATCH_TRACKING],
            n < 0,  # False, at run time (see NOTE)
            n < 0,
        )
        node = nodes[0]
        if node < 0:
            return -1, -1, 0
        best = 0
        top = weights[state_size, node]
        for a in range(1, n_actions):
            if weights[state_size + a, node] > top:
                top = weights[state_size + a, node]
                best = a
        ties = 0
        for a in range(n_actions):
            if weights[state_size + a, node] == top:
                ties += 1
        return node, best, ties

    def state_overlap_into(weights, n, start, stop, x, out):
        """|x ∧ w_j^1| of every node into the buffer ``out``; the state field is rows start:stop."""
        _ = digest
        kernels.field_overlap_into(weights, start, stop, n, x, out)

    compile_ = kernels.compile_kernel
    return (
        compile_(observe_step),
        compile_(direct_code_access),
        compile_(q_values),
        compile_(state_overlap_into),
    )


def _digest() -> str:
    import hashlib

    extra = hashlib.sha256()
    for function in (kernels._search_rows, kernels._node_field_overlap):
        extra.update(function.__code__.co_code)
        extra.update(repr(function.__code__.co_consts).encode())
    return kernels.jitable_digest() + extra.hexdigest()


if AVAILABLE:
    observe_step, act_step, q_values_step, state_overlap_into = _build(_digest())
else:  # pragma: no cover
    observe_step = act_step = q_values_step = state_overlap_into = None


#: What the first compiled agent of a process says when numba has no cached step to load.
FIRST_COMPILE_NOTICE = (
    "flfalcon: compiling the FALCON step with numba for this installation, about half a minute "
    "(longer on a busy machine) before the first step; later runs load it from numba's cache\n"
)
_compile_announced = False


def step_cache_is_cold() -> bool:
    """Whether numba has no cached observe step on disk, so the first call will compile it.

    Read from the cache's index file, which numba writes beside the module. An index from an
    older build of the step also counts as warm: numba then recompiles without a notice.
    """
    try:
        index = observe_step._cache._cache_file._index_path  # numba's FunctionCache
    except AttributeError:  # no on-disk cache (read-only install), or numba's layout changed
        return not observe_step.overloads
    return not observe_step.overloads and not os.path.exists(index)


def announce_first_compile(stream=None) -> bool:
    """Say once per process, on stderr, that the first step compiles, when the cache is cold.

    Returns whether it said so. A progress bar would otherwise stand still without a word.
    """
    global _compile_announced
    if _compile_announced or not AVAILABLE or not step_cache_is_cold():
        return False
    _compile_announced = True
    stream = sys.stderr if stream is None else stream
    stream.write(FIRST_COMPILE_NOTICE)
    stream.flush()
    return True
