"""The Fusion ART engine: search, learning, pruning and input checks."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from flfalcon.art import UNCOMMITTED, FusionART, kernels, norm

STATE_ONLY = ("state",)
KERNELS = ["numpy"] + (["numba"] if kernels.AVAILABLE else [])


@pytest.fixture(params=KERNELS)
def kernel(request):
    """Every search test runs on both the numpy and the compiled search."""
    return request.param


def network(nodes, sizes=(2, 2, 2), **kwargs):
    kwargs.setdefault("kernel", "numpy")
    """A network whose committed nodes are exactly ``nodes`` (lists of per-field templates)."""
    net = FusionART(sizes, **kwargs)
    for templates in nodes:
        net.commit([np.asarray(t, dtype=float) for t in templates])
    return net


# ---------------------------------------------------------------- hand-built searches


def test_match_tracking_skips_a_node_that_passes_the_original_vigilance(kernel):
    # Input state x = (0.5, 0.5), |x| = 1; choice over the state field only.
    #   A: w = (0.5, 0.455): m = 0.955, T = 1/3 · 0.955 / 1.055 = 0.30174; fails reward.
    #   B: w = (0.5, 0.452): m = 0.952, T = 1/3 · 0.952 / 1.052 = 0.30165; passes reward.
    #   C: w = (0.9, 0.48):  m = 0.98,  T = 1/3 · 0.98 / 1.48 = 0.22072; passes reward.
    # A fails on the reward field, so ρ^1 rises to 0.956; B (0.952) now fails too, although it
    # passes the original 0.95; C resonates.
    net = network(
        kernel=kernel,
        nodes=[
            [(0.5, 0.455), (1, 0), (0.2, 0.8)],
            [(0.5, 0.452), (1, 0), (0.7, 0.3)],
            [(0.9, 0.48), (1, 0), (0.9, 0.1)],
        ],
    )
    inputs = [np.array([0.5, 0.5]), np.ones(2), np.array([1.0, 0.0])]
    choice = net.choice(inputs, STATE_ONLY)
    np.testing.assert_allclose(choice, [0.955 / 1.055 / 3, 0.952 / 1.052 / 3, 0.98 / 1.48 / 3])
    np.testing.assert_allclose(net.match(inputs)[:, 0], [0.955, 0.952, 0.98])
    result = net.search(inputs, (0.95, 0.0, 0.5), STATE_ONLY)
    assert result.node == 2
    assert result.state_vigilance == pytest.approx(0.956)


def test_without_the_failing_node_the_lower_match_wins(kernel):
    # Same as above with A's reward passing: A resonates first, at the original vigilance.
    net = network(
        kernel=kernel,
        nodes=[
            [(0.5, 0.455), (1, 0), (0.6, 0.4)],
            [(0.5, 0.452), (1, 0), (0.7, 0.3)],
        ],
    )
    inputs = [np.array([0.5, 0.5]), np.ones(2), np.array([1.0, 0.0])]
    result = net.search(inputs, (0.95, 0.0, 0.5), STATE_ONLY)
    assert (result.node, result.state_vigilance) == (0, 0.95)


def test_uncommitted_node_competes_with_its_own_choice_value(kernel):
    # x = (1, 1): T_uncommitted = 1/3 · 2 / 2.1 = 0.31746. The node w = (1, 0.9) matches
    # m = 1.9 / 2 = 0.95 >= 0.9 but scores T = 1/3 · 1.9 / 2.0 = 0.31667 < 0.31746, so the
    # uncommitted node wins the competition before the node is ever tried.
    net = network(kernel=kernel, nodes=[[(1.0, 0.9), (1, 0), (1, 0)]])
    inputs = [np.ones(2), np.ones(2), np.ones(2)]
    assert net.uncommitted_choice(inputs, STATE_ONLY) == pytest.approx(2 / 2.1 / 3)
    assert net.choice(inputs, STATE_ONLY)[0] == pytest.approx(1.9 / 2.0 / 3)
    assert net.search(inputs, (0.9, 0.0, 0.0), STATE_ONLY).node == UNCOMMITTED
    # A node with a perfect state match scores at least as high as the uncommitted node.
    net.commit([np.ones(2), np.array([0.0, 1.0]), np.ones(2)])
    assert net.search(inputs, (0.9, 0.0, 0.0), STATE_ONLY).node == 1


def test_ties_go_to_the_earlier_node(kernel):
    twin = [(0.5, 0.5), (1, 0), (0.5, 0.5)]
    net = network(kernel=kernel, nodes=[twin, twin, twin])
    result = net.search([np.array([0.5, 0.5]), np.ones(2), np.ones(2)], (0.9, 0.0, 0.0))
    assert result.node == 0


def test_empty_network_returns_uncommitted():
    net = FusionART((2, 2, 2))
    result = net.search([np.ones(2)] * 3, (0.95, 0.0, 0.0))
    assert result.node == UNCOMMITTED and not result.committed


def test_learn_commits_then_learns_with_eq1():
    net = FusionART((2, 2, 2))
    x = [np.array([0.2, 0.8]), np.array([1.0, 0.0]), np.array([0.6, 0.4])]
    first = net.learn(x, (0.95, 1.0, 0.5))
    assert first.new_node and first.node == 0 and net.n_nodes == 1
    np.testing.assert_array_equal(net.templates()[0], [0.2, 0.8, 1.0, 0.0, 0.6, 0.4])
    assert net.confidence[0] == 0.5 and net.age[0] == 0
    # Same state and action, reward (0.5, 0.5): reward match = (0.5 + 0.4) / 1 = 0.9 >= 0.5,
    # so node 0 learns: w^3 ← x^3 ∧ w^3 = (0.5, 0.4) with β = 1.
    second = net.learn([x[0], x[1], np.array([0.5, 0.5])], (0.95, 1.0, 0.5))
    assert not second.new_node and second.node == 0 and net.n_nodes == 1
    np.testing.assert_array_equal(net.readout(0, "reward"), [0.5, 0.4])


def test_learn_with_bilearn_moves_the_reward_template_both_ways():
    net = FusionART((2, 2, 2), learning_rule="bidirectional", learning_rates=(1.0, 1.0, 0.5))
    net.learn([np.array([0.2, 0.8]), np.array([1.0, 0.0]), np.array([0.6, 0.4])], (0.95, 1, 0.5))
    # x^3 = (0.8, 0.2), w^3 = (0.6, 0.4), β^3 = 0.5:
    # 0.5 · (0.8, 0.4) + 0.5 · (0.6, 0.2) = (0.7, 0.3): the Q value rose from 0.6 to 0.7.
    net.learn([np.array([0.2, 0.8]), np.array([1.0, 0.0]), np.array([0.8, 0.2])], (0.95, 1, 0.0))
    np.testing.assert_allclose(net.readout(0, "reward"), [0.7, 0.3])
    np.testing.assert_array_equal(net.readout(0, "state"), [0.2, 0.8])


def test_action_readout():
    net = network([[(0.5, 0.5), (0.0, 1.0), (0.9, 0.1)]])
    np.testing.assert_array_equal(net.activity_readout(0, "action", np.ones(2)), [0.0, 1.0])
    np.testing.assert_array_equal(net.readout(UNCOMMITTED, "reward"), [1.0, 1.0])


def test_perfect_mismatch_rule_overwrites_only_when_enabled(kernel):
    node = [(0.3, 0.7), (1, 0), (0.9, 0.1)]
    x = [np.array([0.3, 0.7]), np.array([0.0, 1.0]), np.array([0.4, 0.6])]
    # The state matches perfectly but the action field fails vigilance 1.0. Choice over the
    # state alone, T = 1/3 · 1 / 1.1, beats the uncommitted node's 1/3 · 1 / 2.1.
    rho = (0.95, 1.0, 0.0)
    off = network(kernel=kernel, nodes=[node])
    assert off.search(x, rho, STATE_ONLY).node == UNCOMMITTED
    assert off.learn(x, rho, STATE_ONLY).new_node and off.n_nodes == 2
    on = network(kernel=kernel, nodes=[node], overwrite_on_perfect_mismatch=True)
    assert on.search(x, rho, STATE_ONLY).node == UNCOMMITTED
    result = on.search(x, rho, STATE_ONLY, allow_perfect_mismatch=True)
    assert result.node == 0 and result.perfect_mismatch
    learned = on.learn(x, rho, STATE_ONLY)
    assert learned.node == 0 and not learned.new_node and on.n_nodes == 1
    np.testing.assert_array_equal(on.templates()[0], np.concatenate(x))


# ---------------------------------------------------------------- against a per-node loop


def sequential_sum(values):
    total = 0.0
    for v in values:
        total += float(v)
    return total


def loop_search(nodes, inputs, vigilances, fields, alpha, gamma, psi, allow_perfect_mismatch):
    """Algorithm 1 written node by node, as plainly as possible."""
    sizes = [len(x) for x in inputs]

    def choice_of(templates):
        total = 0.0
        for k in fields:
            overlap = sequential_sum(np.minimum(inputs[k], templates[k]))
            total += gamma[k] * overlap / (alpha[k] + sequential_sum(templates[k]))
        return total

    def match_of(templates, k):
        size = sequential_sum(inputs[k])
        if size == 0.0:
            return 1.0
        return sequential_sum(np.minimum(inputs[k], templates[k])) / size

    uncommitted = [np.ones(d) for d in sizes]
    scores = {j: choice_of(t) for j, t in enumerate(nodes)}
    scores[len(nodes)] = choice_of(uncommitted)
    state_vigilance = vigilances[0]
    while True:
        # The highest choice; the lower index on a tie. The uncommitted node has the last index.
        winner = max(scores, key=lambda j: (scores[j], -j))
        if winner == len(nodes):
            return UNCOMMITTED, state_vigilance
        matches = [match_of(nodes[winner], k) for k in range(len(sizes))]
        passes = matches[0] >= state_vigilance and all(
            m >= r for m, r in zip(matches[1:], vigilances[1:], strict=True)
        )
        if passes or (allow_perfect_mismatch and matches[0] >= 1.0):
            return winner, state_vigilance
        state_vigilance = max(state_vigilance, min(matches[0] + psi, 1.0))
        del scores[winner]  # reset: T_J is out of this search


# Coarse values make ties, perfect matches and exact vigilance boundaries common.
coarse = st.sampled_from([0.0, 0.25, 0.5, 0.75, 0.9, 0.95, 1.0])
value = st.one_of(coarse, st.floats(0.0, 1.0))
SIZES = (3, 2, 2)


@st.composite
def search_cases(draw):
    n_nodes = draw(st.integers(0, 40))
    nodes = [
        [np.array(draw(st.lists(value, min_size=d, max_size=d))) for d in SIZES]
        for _ in range(n_nodes)
    ]
    inputs = [np.array(draw(st.lists(value, min_size=d, max_size=d))) for d in SIZES]
    vigilances = tuple(draw(st.lists(value, min_size=3, max_size=3)))
    fields = draw(st.sets(st.integers(0, 2), min_size=1))
    allow_pm = draw(st.booleans())
    return nodes, inputs, vigilances, sorted(fields), allow_pm


@settings(max_examples=500, deadline=None)
@given(search_cases())
def test_vectorized_search_equals_per_node_loop(case):
    nodes, inputs, vigilances, fields, allow_pm = case
    expected = loop_search(
        nodes, inputs, vigilances, fields, (0.1, 0.2, 0.05), (0.5, 0.3, 0.2), 0.001, allow_pm
    )
    for kernel in KERNELS:
        net = network(
            nodes,
            SIZES,
            choice_parameters=(0.1, 0.2, 0.05),
            contributions=(0.5, 0.3, 0.2),
            kernel=kernel,
        )
        result = net.search(inputs, vigilances, fields, allow_perfect_mismatch=allow_pm)
        assert (result.node, result.state_vigilance) == expected, kernel
    # Match tracking never lowered the vigilance, and the winner passes every vigilance.
    assert result.state_vigilance >= vigilances[0]
    if result.committed and not result.perfect_mismatch:
        matches = net.match(inputs)[result.node]
        assert matches[0] >= result.state_vigilance
        assert np.all(matches >= np.asarray(vigilances))


@st.composite
def norm_one_cases(draw):
    """Fields 1 and 2 whose inputs sum to exactly 1 (a one-hot action, R = (1, 0) or an even
    split), with template values on the vigilance grid: the compiled search compares such a
    field's overlap with ρ^k without dividing by its norm."""
    n_nodes = draw(st.integers(1, 30))
    norm_one = st.sampled_from([(1.0, 0.0), (0.0, 1.0), (0.25, 0.75), (0.5, 0.5)])
    nodes = [
        [np.array(draw(st.lists(value, min_size=3, max_size=3)))]
        + [np.array(draw(st.lists(coarse, min_size=2, max_size=2))) for _ in range(2)]
        for _ in range(n_nodes)
    ]
    inputs = [np.array(draw(st.lists(value, min_size=3, max_size=3)))]
    inputs += [np.array(draw(norm_one)) for _ in range(2)]
    vigilances = (draw(value), draw(coarse), draw(coarse))
    return nodes, inputs, vigilances, sorted(draw(st.sets(st.integers(0, 2), min_size=1)))


@settings(max_examples=300, deadline=None)
@given(norm_one_cases())
def test_a_field_of_norm_one_passes_exactly_where_its_match_reaches_the_vigilance(case):
    # Templates on the grid put many matches exactly on ρ^k, where >= must hold and > must not.
    nodes, inputs, vigilances, fields = case
    expected = loop_search(nodes, inputs, vigilances, fields, [0.1] * 3, [1 / 3] * 3, 0.001, False)
    for kernel in KERNELS:
        net = network(nodes, SIZES, kernel=kernel)
        result = net.search(inputs, vigilances, fields)
        assert (result.node, result.state_vigilance) == expected, kernel


def test_vectorized_search_equals_loop_on_thousands_of_random_networks(kernel):
    # 3,000 seeded networks: coarse values (ties, perfect matches, exact boundaries) mixed with
    # continuous ones, random vigilances, choice fields and the perfect-mismatch rule.
    rng = np.random.default_rng(11)
    grid = np.array([0.0, 0.25, 0.5, 0.75, 0.9, 0.95, 1.0])

    def draw(shape):
        coarse = rng.choice(grid, size=shape)
        return np.where(rng.random(shape) < 0.5, coarse, rng.random(shape))

    for trial in range(3000):
        n = int(rng.integers(0, 30))
        nodes = [[draw(d) for d in SIZES] for _ in range(n)]
        inputs = [draw(d) for d in SIZES]
        vigilances = tuple(float(v) for v in draw(3))
        fields = sorted(set(rng.choice(3, size=int(rng.integers(1, 4))).tolist()))
        allow_pm = bool(rng.random() < 0.3)
        net = network(nodes, SIZES, kernel=kernel)
        result = net.search(inputs, vigilances, fields, allow_perfect_mismatch=allow_pm)
        expected = loop_search(
            nodes, inputs, vigilances, fields, [0.1] * 3, [1 / 3] * 3, 0.001, allow_pm
        )
        assert (result.node, result.state_vigilance) == expected, trial


def test_vectorized_search_equals_loop_on_large_networks(kernel):
    # Hundreds of candidates exercise the chunked walk through the sorted nodes.
    rng = np.random.default_rng(7)
    sizes = (18, 5, 2)
    for trial in range(300):
        n = int(rng.integers(20, 400))
        base = rng.random(sizes[0])
        nodes = [
            [np.clip(base + rng.normal(0, 0.02, sizes[0]), 0, 1), rng.random(5), rng.random(2)]
            for _ in range(n)
        ]
        inputs = [base, np.ones(5), np.array([1.0, 0.0])]
        vigilances = (float(rng.uniform(0.9, 1.0)), 0.0, float(rng.uniform(0.5, 1.0)))
        net = network(nodes, sizes, kernel=kernel)
        result = net.search(inputs, vigilances)
        expected = loop_search(
            nodes, inputs, vigilances, [0, 1, 2], [0.1] * 3, [1 / 3] * 3, 0.001, False
        )
        assert (result.node, result.state_vigilance) == expected, trial


# ---------------------------------------------------------------- invariants under learning


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.lists(st.floats(0.0, 1.0), min_size=6, max_size=6), min_size=1, max_size=30),
    st.sampled_from(["standard", "bidirectional"]),
    st.lists(st.floats(0.0, 1.0), min_size=3, max_size=3),
    st.floats(0.0, 1.0),
)
def test_templates_stay_in_unit_interval(rows, rule, rates, state_vigilance):
    net = FusionART((2, 2, 2), learning_rule=rule, learning_rates=rates)
    for row in rows:
        x = np.asarray(row)
        net.learn([x[:2], x[2:4], x[4:]], (state_vigilance, 0.5, 0.5))
        templates = net.templates()
        assert np.all(templates >= 0.0) and np.all(templates <= 1.0)


def test_capacity_doubles_and_keeps_nodes():
    net = FusionART((3, 2, 2), initial_capacity=1)
    rng = np.random.default_rng(0)
    rows = rng.random((100, 7))
    for row in rows:
        net.commit([row[:3], row[3:5], row[5:]])
    assert net.n_nodes == 100 and net.capacity == 128
    np.testing.assert_array_equal(net.templates(), rows)


# ---------------------------------------------------------------- confidence and pruning


def test_reinforce_decay_and_age():
    net = network([[(0.5, 0.5), (1, 0), (1, 0)], [(0.2, 0.2), (0, 1), (0, 1)]])
    net.reinforce(1)  # 0.5 + 0.5 · 0.5 = 0.75
    net.decay_and_age()  # · (1 − 0.0005)
    np.testing.assert_allclose(net.confidence, [0.5 * 0.9995, 0.75 * 0.9995])
    np.testing.assert_array_equal(net.age, [1, 1])


def test_pruning_removes_exactly_the_named_nodes():
    rng = np.random.default_rng(1)
    rows = rng.random((6, 6))
    net = network([[r[:2], r[2:4], r[4:]] for r in rows])
    # Node 0 and 3 are reinforced twice: 0.5 -> 0.75 -> 0.875; node 5 once: 0.75.
    for node in (0, 0, 3, 3, 5):
        net.reinforce(node)
    for _ in range(49):
        net.decay_and_age()
    # Age 49 < 50: nothing goes yet, though nodes 1, 2, 4 have c < 0.65.
    assert net.prune().size == 0 and net.n_nodes == 6
    net.decay_and_age()
    # Age 50. Confidence: 0.5·0.9995^50 ≈ 0.4877 (nodes 1, 2, 4), 0.875·0.9995^50 ≈ 0.8534,
    # 0.75·0.9995^50 ≈ 0.7315: exactly nodes 1, 2 and 4 go.
    removed = net.prune()
    np.testing.assert_array_equal(removed, [1, 2, 4])
    assert net.n_nodes == 3
    np.testing.assert_array_equal(net.templates(), rows[[0, 3, 5]])
    np.testing.assert_allclose(net.confidence, np.array([0.875, 0.875, 0.75]) * 0.9995**50)
    np.testing.assert_array_equal(net.age, [50, 50, 50])
    # The search still sees the kept nodes at their new indices.
    r = rows[5]
    assert net.search([r[:2], r[2:4], r[4:]], (1.0, 1.0, 1.0)).node == 2


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 120)), min_size=1, max_size=20))
def test_pruning_matches_the_rule_for_random_histories(history):
    net = FusionART((1, 1, 1))
    confidence, age = [], []
    for reinforcements, trials in history:
        net.commit([np.array([0.5])] * 3)
        j = net.n_nodes - 1
        for _ in range(reinforcements):
            net.reinforce(j)
        for _ in range(trials % 60):
            net.decay_and_age()
    confidence, age = net.confidence.copy(), net.age.copy()
    expected = [j for j in range(len(age)) if confidence[j] < 0.65 and age[j] >= 50]
    np.testing.assert_array_equal(net.prune(), expected)
    kept = [j for j in range(len(age)) if j not in expected]
    np.testing.assert_array_equal(net.confidence, confidence[kept])
    np.testing.assert_array_equal(net.age, age[kept])


@pytest.mark.skipif(not kernels.AVAILABLE, reason="numba is not installed")
@settings(max_examples=80, deadline=None)
@given(
    n=st.integers(1, 70),
    seed=st.integers(0, 2**32 - 1),
    doomed_share=st.sampled_from([0.0, 0.05, 0.3, 0.9, 1.0]),
)
def test_compiled_pruning_moves_the_nodes_as_numpy_does(n, seed, doomed_share):
    """kernels.keep_nodes, which compacts the node arrays in place, against the numpy path."""
    rng = np.random.default_rng(seed)
    rows = rng.random((n, 6))
    nets = {kernel: network([[r[:2], r[2:4], r[4:]] for r in rows], kernel=kernel)
            for kernel in ("numpy", "numba")}  # fmt: skip
    doomed = rng.random(n) < doomed_share
    for net in nets.values():
        for j in np.flatnonzero(~doomed):  # reinforced nodes stay above c^rec = 0.65
            net.reinforce(int(j))
        for _ in range(50):
            net.decay_and_age()
        net.reinforce(0)  # capacity and order as training leaves them; node 0 may still go
    removed = {kernel: net.prune() for kernel, net in nets.items()}
    np.testing.assert_array_equal(removed["numba"], removed["numpy"])
    kept = [j for j in range(n) if j not in set(removed["numpy"].tolist())]
    np.testing.assert_array_equal(nets["numba"].templates(), rows[kept])
    numba_state, numpy_state = nets["numba"].get_state(), nets["numpy"].get_state()
    for name, array in numpy_state.items():
        assert numba_state[name].tobytes() == array.tobytes(), name


def test_state_round_trip():
    rng = np.random.default_rng(2)
    net = network([[r[:2], r[2:4], r[4:]] for r in rng.random((5, 6))])
    net.reinforce(3)
    copy = FusionART((2, 2, 2))
    copy.set_state(**net.get_state())
    np.testing.assert_array_equal(copy.templates(), net.templates())
    np.testing.assert_array_equal(copy.confidence, net.confidence)
    x = [rng.random(2), rng.random(2), rng.random(2)]
    assert copy.search(x, (0.5, 0.0, 0.0)) == net.search(x, (0.5, 0.0, 0.0))


# ---------------------------------------------------------------- bad input


@pytest.mark.parametrize(
    ("inputs", "message"),
    [
        (
            [np.ones(17), np.ones(5), np.ones(2)],
            "state field has 17 values, the network expects 18",
        ),
        ([np.ones(18), np.ones(4), np.ones(2)], "action field has 4 values, the network expects 5"),
        ([np.ones(18), np.ones(5), np.array([np.nan, 1.0])], "reward field has NaN or inf"),
        ([np.ones(18), np.ones(5), np.array([1.5, 0.0])], r"outside \[0, 1\]"),
        ([np.full(18, -0.1), np.ones(5), np.ones(2)], r"state field has values outside \[0, 1\]"),
        ([np.ones((18, 1)), np.ones(5), np.ones(2)], "1-D vector of 18 values"),
        ([np.ones(18), np.ones(5)], "expected 3 input fields"),
        ([np.ones(18), ["a"] * 5, np.ones(2)], "action field must be numeric"),
    ],
)
def test_bad_inputs_name_what_was_expected(inputs, message):
    net = FusionART((18, 5, 2))
    with pytest.raises(ValueError, match=message):
        net.search(inputs, (0.95, 0.0, 0.0))
    with pytest.raises(ValueError, match=message):
        net.learn(inputs, (0.95, 1.0, 0.5))


def test_unknown_learning_rule():
    with pytest.raises(ValueError, match="unknown learning_rule 'fast'; expected one of"):
        FusionART((2, 2, 2), learning_rule="fast")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"choice_parameters": (0.1, 0.1)}, "choice_parameters needs one value per field"),
        ({"learning_rates": 1.5}, r"learning_rates must lie in \[0, 1\]"),
        ({"choice_parameters": 0.0}, "choice_parameters must be > 0"),
        ({"match_tracking_step": -0.001}, r"match_tracking_step must lie in \[0, 1\], got -0.001"),
        ({"match_tracking_step": float("nan")}, r"match_tracking_step must lie in \[0, 1\]"),
    ],
)
def test_bad_parameters(kwargs, message):
    with pytest.raises(ValueError, match=message):
        FusionART((2, 2, 2), **kwargs)


def test_bad_vigilance_and_fields():
    net = FusionART((2, 2, 2))
    x = [np.ones(2)] * 3
    with pytest.raises(ValueError, match=r"vigilances must lie in \[0, 1\]"):
        net.search(x, (1.2, 0.0, 0.0))
    with pytest.raises(ValueError, match="expected 3 vigilances"):
        net.search(x, (0.9, 0.0))
    with pytest.raises(ValueError, match="unknown field 'value'"):
        net.search(x, (0.9, 0.0, 0.0), choice_fields=("value",))
    with pytest.raises(ValueError, match="not a committed node"):
        net.reinforce(0)


def test_set_state_rejects_bad_arrays():
    net = FusionART((2, 2, 2))
    with pytest.raises(ValueError, match=r"templates must have shape \(n, 6\)"):
        net.set_state(np.ones((3, 5)), np.ones(3), np.zeros(3, dtype=int))
    with pytest.raises(ValueError, match=r"templates must be finite values in \[0, 1\]"):
        net.set_state(np.full((3, 6), 2.0), np.ones(3), np.zeros(3, dtype=int))


def test_batched_search_equals_one_search_per_row(kernel):
    # The agent's Q lookups: one shared state overlap, one action-field row per action.
    rng = np.random.default_rng(5)
    base = rng.random(18)
    nodes = [
        [np.clip(base + rng.normal(0, 0.03, 18), 0, 1), np.eye(5)[j % 5], rng.random(2)]
        for j in range(300)
    ]
    net = network(nodes, (18, 5, 2), kernel=kernel)
    for _ in range(50):
        x = np.clip(base + rng.normal(0, 0.03, 18), 0, 1)
        state_overlap = net.field_overlap(0, x)
        shared = (state_overlap, net.field_rows(1), net.template_norms(2))
        norms = (float(norm(x)), 1.0, 2.0)
        vigilance = (float(rng.uniform(0.9, 1.0)), 0.0, 0.0)
        nodes_found, vigilances, _ = net.search_batch(shared, norms, vigilance, (0, 1))
        for a in range(5):
            one = net.search([x, np.eye(5)[a], np.ones(2)], vigilance, ("state", "action"))
            assert (nodes_found[a], vigilances[a]) == (one.node, one.state_vigilance)


@pytest.mark.parametrize("kernel", KERNELS)
def test_batched_search_with_a_state_per_row_equals_one_search_per_row(kernel):
    # Rows may carry their own state overlap; a shared field is then the one broadcast.
    rng = np.random.default_rng(11)
    base = rng.random(18)
    nodes = [
        [np.clip(base + rng.normal(0, 0.05, 18), 0, 1), np.eye(5)[j % 5], rng.random(2)]
        for j in range(200)
    ]
    net = network(nodes, (18, 5, 2), kernel=kernel)
    for _ in range(30):
        states = [np.clip(base + rng.normal(0, 0.05, 18), 0, 1) for _ in range(4)]
        # The rows share one set of input norms, so each call checks the row they belong to.
        overlaps = np.stack([net.field_overlap(0, x) for x in states])
        action = np.eye(5)[int(rng.integers(5))]
        rows = (overlaps, net.component(18 + int(np.argmax(action))), net.template_norms(2))
        for i, x in enumerate(states):
            vigilance = (float(rng.uniform(0.5, 1.0)), 0.0, 0.0)
            found, raised, _ = net.search_batch(rows, (float(norm(x)), 1.0, 2.0), vigilance, (0, 1))
            one = net.search([x, action, np.ones(2)], vigilance, ("state", "action"))
            assert (found[i], raised[i]) == (one.node, one.state_vigilance)


def test_kernels_agree_on_a_learning_network():
    if len(KERNELS) < 2:
        pytest.skip("numba is not installed")
    rng = np.random.default_rng(9)
    nets = [FusionART((6, 3, 2), kernel=k, learning_rule="bidirectional") for k in KERNELS]
    for _ in range(3000):
        x = [rng.random(6).round(1), np.eye(3)[rng.integers(3)], np.array([0.3, 0.7])]
        rho = (float(rng.uniform(0.6, 1.0)), 1.0, float(rng.uniform(0, 1)))
        results = [net.learn(x, rho) for net in nets]
        assert results[0] == results[1]
    np.testing.assert_array_equal(nets[0].templates(), nets[1].templates())


def match_tracking_ladder(pairs):
    """A network whose search fails ``pairs`` jumps in a row before it resonates.

    Input x = (1, 0), so a node's state match is w_0; choice over the state field only, with
    γ = 1/3 and α = 0.1: T = r / 3 with r = w_0 / (0.1 + w_0 + w_1), and the uncommitted node's
    r is 1 / 2.1 = 0.476. Pair i has match s_i = 0.5 + 0.011 i and r falling with i from 0.82
    by 0.02 a pair (w_1 sets it):
    - A_i fails the reward vigilance (R template 0.2 < 0.5), so it only raises ρ^1 to
      s_i + 0.001 when B_i is tried;
    - B_i (match s_i - 0.005) passes the reward field, so it is the next jump's target, and
      fails, being under the raised ρ^1. B_{i+1}'s match is again above it.
    The last node, C, matches fully and has the lowest choice: it resonates.
    """
    nodes = []
    for i in range(pairs):
        s = 0.5 + 0.011 * i
        for match, ratio, reward in ((s, 0.82 - 0.02 * i, 0.2), (s - 0.005, 0.81 - 0.02 * i, 0.9)):
            nodes.append([(match, match / ratio - 0.1 - match), (1.0, 0.0), (reward, 1 - reward)])
    nodes.append([(1.0, 0.9), (1.0, 0.0), (0.9, 0.1)])  # C: r = 1 / 2.0, under every pair's
    inputs = [np.array([1.0, 0.0]), np.array([1.0, 0.0]), np.array([1.0, 0.0])]
    return nodes, inputs, (0.3, 0.0, 0.5)


@pytest.mark.parametrize("pairs", [3, 8, 9, 14])
def test_a_search_that_fails_many_jumps_walks_the_rest_in_choice_order(kernel, pairs):
    # The compiled search jumps at most 8 times, then walks the remaining candidates sorted by
    # choice (kernels._descending): 8 or more failing pairs need that walk, 3 do not. Every
    # kernel must find what Algorithm 1, node by node, finds: C, with the same ρ^1.
    nodes, inputs, vigilances = match_tracking_ladder(pairs)
    expected = loop_search(nodes, inputs, vigilances, [0], [0.1] * 3, [1 / 3] * 3, 0.001, False)
    assert expected[0] == 2 * pairs  # C, past every pair
    net = network(nodes, kernel=kernel)
    result = net.search(inputs, vigilances, [0])
    assert (result.node, result.state_vigilance) == expected


@settings(max_examples=300, deadline=None)
@given(
    st.lists(st.sampled_from([0.0, 0.25, 0.5, 1.0, -0.0]), max_size=40),
    st.data(),
)
def test_descending_order_is_a_stable_sort_by_falling_value(values, data):
    # kernels._descending replaces np.argsort(-values, kind="mergesort") over the selected
    # indices (ties kept in index order); coarse values make many ties.
    values = np.array(values, dtype=float)
    selected = np.array(data.draw(st.lists(st.booleans(), min_size=values.size,
                                           max_size=values.size)), dtype=bool)  # fmt: skip
    chosen = np.flatnonzero(selected)
    expected = chosen[np.argsort(-values[chosen], kind="mergesort")]
    np.testing.assert_array_equal(kernels._descending(values, selected), expected)
