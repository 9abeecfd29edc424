"""The hyperparameters of every FALCON system, in one dataclass.

Defaults are Table I of Teng & Tan 2015 and the 2008 NTU simulator's values; each field's
documentation gives its meaning, default, valid range and source. Four switches choose the
system; a preset is only a name for one combination of them. Every reading the paper leaves
open is a field here too, so a user can change it (the design record, docs/choices.md, gives
each one's reason).
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass, fields
from typing import Any

from flfalcon.rules import QPOLAR_UPDATE_MODES
from flfalcon.rules.polarization import QPOLAR_SCOPES

Q_ESTIMATES = ("bounded", "qpolar", "certainty")
VIGILANCE_ADAPTATIONS = ("none", "downward", "bidirectional")
ADAPTATION_SIGNALS = ("polarized", "estimated")
TEMPLATE_LEARNING = ("standard", "bidirectional")
DCA_CHOICE_FIELDS = ("all", "state")
ADAPTED_VIGILANCE_MODES = ("learn", "learn_and_perform")
CONFIDENCE_REINFORCEMENT = ("positive_polarity", "always")
Q_LOOKUPS = ("paper", "simulator", "hybrid")
ONE_HOT_CODINGS = ("plain", "complement")
AGE_UNITS = ("trials", "steps")
TERMINAL_UPDATES = ("bootstrap", "assign")
EXPLORATIONS = ("uniform", "knowledge_based")


def _plain(value: Any) -> Any:
    """A numpy scalar as the Python number it holds, so it validates and saves like one."""
    if isinstance(value, numbers.Number) and not isinstance(value, bool) and hasattr(value, "item"):
        return value.item()
    return value


def _bound_values(part: Any) -> float | tuple[float, ...]:
    """One side of ``observation_bounds``: a number (for every component) or a list of them."""
    part = _plain(part)
    if isinstance(part, numbers.Real) and not isinstance(part, bool):
        return float(part)
    return tuple(float(_plain(v)) for v in part)


class ParameterSet:
    """What every agent's parameter dataclass shares: checked when made, named, read back."""

    kind = "agent"  # names the agent in the unknown-parameter error

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        raise NotImplementedError

    @classmethod
    def parameter_names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))

    @classmethod
    def check_names(cls, data: dict[str, Any]) -> None:
        """Refuse a saved or given parameter this agent does not have."""
        unknown = sorted(set(data) - set(cls.parameter_names()))
        if unknown:
            raise ValueError(f"unknown {cls.kind} parameters {unknown}")


#: The readings the paper leaves open as release 0.1 had them, before each became a parameter. A
#: saved config without one of these fields was made under this value.
RELEASE_0_1_READINGS = {
    "q_lookup": "hybrid",
    "one_hot_coding": "plain",
    "age_unit": "trials",
    "reinforce_new_nodes": True,
    "terminal_update": "bootstrap",
    "exploration": "uniform",
}


@dataclass
class FalconConfig(ParameterSet):
    """Every parameter of a TD-FALCON / FL-FALCON agent, under a readable name.

    ``FalconConfig()`` is Table I of the paper: TD-FALCON on the paper's domains. Each field
    below gives its meaning, default, valid range and source: [paper] (Teng & Tan 2015),
    [simulator] (the NTU Minefield Navigation Simulator, 2008) or [choice] (neither says; the
    design record gives the reason). :func:`~flfalcon.agents.presets.make_agent` sets the
    generic defaults (:data:`~flfalcon.agents.presets.GENERIC_DEFAULTS`) on other
    environments; ``validate`` refuses any value outside its range with a one-line message.
    """

    kind = "FALCON"

    # Each field's documentation gives its meaning, default, valid range and source: [paper]
    # (Teng & Tan 2015: an equation, Algorithm 1 or 2, Table I), [simulator] (the NTU Minefield
    # Navigation Simulator, 2008), or [choice] (neither says; ours, with its reason in the
    # design record, docs/choices.md).

    # --- the four switches: a preset is a name for one combination of them
    #: The Q estimate: ``"bounded"`` (bounded Q-learning, eqs. (2)(3)), ``"qpolar"`` (QPolar,
    #: eq. (4)) or ``"certainty"`` (Certainty-Q, eq. (5)). Default ``"bounded"``. [paper]
    q_estimate: str = "bounded"
    #: How the reward vigilance ρ³ adapts: ``"none"``, ``"downward"`` (eq. (6)) or
    #: ``"bidirectional"`` (BiReward). Default ``"none"``. [paper]
    reward_vigilance_adaptation: str = "none"
    #: The signal of the ρ³ adaptation: ``"polarized"`` (PolarizedQ: this step's polarized
    #: Q_new, before LEARN) or ``"estimated"`` (estQ: Q(s, a) read back after LEARN, applied from
    #: the next step). Default ``"polarized"``. [paper]
    adaptation_signal: str = "polarized"
    #: Template learning: ``"standard"`` (eq. (1)) or ``"bidirectional"`` (BiLearn, eq. (7)).
    #: Default ``"standard"``. [paper]
    template_learning: str = "standard"

    # --- Fusion ART, per field (state, action, reward)
    #: α^k, the choice parameters of the state, action and reward fields: three numbers in
    #: (0, 1]. Default (0.1, 0.1, 0.1). [paper, Table I]
    choice_parameters: tuple[float, float, float] = (0.1, 0.1, 0.1)
    #: γ^k, each field's contribution to the choice function: three numbers in [0, 1].
    #: Default (1/3, 1/3, 1/3). [paper, Table I]
    contributions: tuple[float, float, float] = (1 / 3, 1 / 3, 1 / 3)
    #: β¹, the state field's learning rate, in [0, 1] (1: fuzzy AND, fast learning).
    #: Default 1.0. [paper, Table I]
    state_learning_rate: float = 1.0
    #: β², the action field's learning rate, in [0, 1]. Default 1.0. [paper, Table I]
    action_learning_rate: float = 1.0
    #: β³, the reward field's learning rate, in [0, 1]. Default 1.0 [paper, Table I]; the
    #: BiLearn presets use 0.5 [choice: with β = 1, eq. (7) equals eq. (1)].
    reward_learning_rate: float = 1.0
    #: ρ¹, the state vigilance, in [0, 1]: how closely a node's state template must match the
    #: state. Higher means more, finer nodes. Default 0.95. [paper, Table I]
    state_vigilance: float = 0.95
    #: ρ² in LEARN, in [0, 1]: 1 lets a node learn only its own action. Default 1.0.
    #: [paper, Table I]
    learn_action_vigilance: float = 1.0
    #: ρ² in PERFORM (Direct Code Access), in [0, 1]. Default 0.0. [paper, Table I]
    perform_action_vigilance: float = 0.0
    #: ψ, match tracking's step: after a mismatch the state vigilance rises to the node's match
    #: plus ψ, for the rest of the search; in [0, 1]. Default 0.001. [paper, Algorithm 1]
    match_tracking_step: float = 0.001
    #: Overwrite node J with the input when its state matches perfectly but another field fails
    #: in LEARN. Default False: Algorithm 1 has no such rule. [simulator]
    overwrite_on_perfect_mismatch: bool = False

    # --- reward vigilance ρ³
    #: ρ³ in LEARN when it does not adapt, in [0, 1]. Default 0.5. [simulator]
    learn_reward_vigilance: float = 0.5
    #: ρ³ in PERFORM when it does not adapt, in [0, 1]. Default 0.0. [simulator]
    perform_reward_vigilance: float = 0.0
    #: The adaptive systems' starting ρ³, in [0, 1]. Default 1.0 [choice: §IV-B asks for "a
    #: high value"].
    initial_reward_vigilance: float = 1.0
    #: Where the adapted ρ³ is used: ``"learn_and_perform"`` or ``"learn"``. Default
    #: ``"learn_and_perform"`` [choice: §IV-B says ρ³ "is used to select cognitive nodes that
    #: recommend action choices" (PERFORM); in LEARN alone it barely acts, since Q moves little
    #: per step and a matching node passes any ρ³ up to about 0.8].
    adapted_vigilance_modes: str = "learn_and_perform"
    #: ν, the adaptation rate of eq. (6) and BiReward, in [0, 1]. Default 0.5. [paper]
    adaptation_rate: float = 0.5
    #: α_u, BiReward's upward scale: a positive finite number. Default 1.05. [paper]
    upper_scale: float = 1.05
    #: α_l, the downward scale of eq. (6) and BiReward: a positive finite number. Default 0.95.
    #: [paper]
    lower_scale: float = 0.95

    # --- temporal difference learning
    #: α of eq. (2), the TD learning rate, in [0, 1]. Default 0.1 [paper, Table I]; 0.5 off the
    #: paper's domains (``GENERIC_DEFAULTS``).
    td_learning_rate: float = 0.1
    #: γ of eq. (3), the discount, in [0, 1] (below 1 with a ``reward_range``). Default 0.5
    #: [paper, Table I]; 0.9 off the paper's domains.
    discount: float = 0.5
    #: The Q of a state-action pair no node holds (the uncommitted node's readout), in [0, 1].
    #: Default 0.5. [simulator]
    initial_q: float = 0.5

    # --- Q-value Polarization, eq. (4)
    #: Q_g, QPolar's starting "good" value, in [0, 1]. Default 0.75. [paper, Table I]
    initial_good_q: float = 0.75
    #: Q_b, QPolar's starting "bad" value, in [0, 1], with Q_b + Q_m ≤ Q_g. Default 0.25.
    #: [paper, Table I]
    initial_bad_q: float = 0.25
    #: Q_m, the least gap QPolar keeps between Q_g and Q_b, in [0, 1]. Default 0.5.
    #: [paper, Table I]
    polarity_margin: float = 0.5
    #: ζ_g, the bound of Q_g (it also caps eq. (5)), in [0, 1]. Default 0.95. [paper, Table I]
    q_upper_bound: float = 0.95
    #: ζ_b, the bound of Q_b, in [0, 1]. Default 0.10. [paper, Table I]
    q_lower_bound: float = 0.10
    #: Which running values QPolar updates: ``"both"`` (every step, Q_g first, then Q_b from the
    #: new Q_g) or ``"polarity"`` (only the side the polarity selects). Default ``"both"``
    #: [choice: the literal reading of eq. (4)].
    qpolar_update: str = "both"

    # --- graded polarization, beyond the paper (docs/classic.md); the defaults are the paper's
    #: κ of ``rules.graded_polarization``, in [0, 1]: Q = Q_new + κ (Q_pol − Q_new); 1 is
    #: eq. (4) / (5) exactly, 0 leaves Q_new as it is. Default 1.0. [choice, beyond the paper]
    polarization_strength: float = 1.0
    #: Whose Q_g and Q_b: ``"agent"`` (one pair, the paper's reading) or ``"state_action"`` (a
    #: pair for each observation and action, kept by the agent; not saved in a model file:
    #: saving warns). Default ``"agent"``. [choice, beyond the paper]
    qpolar_scope: str = "agent"
    #: τ of ``rules.commit_tolerant_vigilance``, in [0, 1]: LEARN's ρ³ is at most 1 − τ, so a
    #: node within τ of Q_new always resonates; 0 is the paper's LEARN. Default 0.0.
    #: [choice, beyond the paper]
    reward_commit_tolerance: float = 0.0

    # --- Certainty-Q, eq. (5)
    #: T, the temperature of eq. (5)'s softmax: a positive finite number. Default 0.5. [paper]
    certainty_temperature: float = 0.5

    # --- action selection: ε-greedy with Direct Code Access
    #: ε at the start, in [0, 1]. Default 0.5. [simulator]
    initial_epsilon: float = 0.5
    #: Subtracted from ε after every trial (or every step, ``epsilon_schedule = "steps"``), in
    #: [0, 1]. Default 0.0005 [simulator]; 2.5e-5 a step off the paper's domains.
    epsilon_decay: float = 0.0005
    #: ε's floor, in [0, 1]. Default 0.005. [simulator]
    min_epsilon: float = 0.005
    #: The fields Direct Code Access chooses over: ``"all"`` (as Algorithm 1 writes it, so nodes
    #: of high Q are preferred) or ``"state"`` (the simulator's). Default ``"all"``. [paper]
    dca_choice_fields: str = "all"

    # --- confidence and pruning
    #: Whether nodes are pruned. Default True [paper]; False off the paper's domains.
    pruning: bool = True
    #: c_j(0), a new node's confidence, in [0, 1]. Default 0.5. [paper, Table I]
    initial_confidence: float = 0.5
    #: η: a reinforced node's confidence becomes c + η (1 − c); in [0, 1]. Default 0.5.
    #: [paper, Table I]
    confidence_reinforcement_rate: float = 0.5
    #: ζ: after every trial every confidence becomes c − ζ c; in [0, 1]. Default 0.0005.
    #: [paper, Table I]
    confidence_decay_rate: float = 0.0005
    #: c^rec: a node below this confidence may be pruned; in [0, 1]. Default 0.65.
    #: [paper, Table I]
    pruning_confidence_threshold: float = 0.65
    #: σ^old: a node is pruned only from this age on, a non-negative integer, counted in the
    #: unit ``age_unit`` names. Default 50. [paper, Table I]
    pruning_age_threshold: int = 50
    #: Which LEARN steps reinforce the resonating node: ``"positive_polarity"`` (steps of
    #: polarity 1) or ``"always"``. Default ``"positive_polarity"`` [choice: the paper says the
    #: winner is reinforced, not when; so pruning removes nodes that never helped].
    confidence_reinforcement: str = "positive_polarity"

    # --- environments without info["polarity"]
    #: The first step's polarity under ``polarity_rule = "reward_increase"`` (no previous
    #: reward to compare with): 0 or 1. Default 0. [choice]
    first_step_polarity: int = 0

    # --- readings the paper leaves open (docs/choices.md gives each one's evidence)
    #: How Q(s, a) is read: ``"paper"`` (vigilance (ρ¹, 1, 0): only a node of action a can
    #: resonate, LEARN's criteria, §IV-A), ``"simulator"`` ((0, 0, 0): the nearest node by
    #: choice) or ``"hybrid"`` ((ρ¹, 0, 0), release 0.1's, which can read another action's node
    #: at the same state). Default ``"paper"``. [paper]
    q_lookup: str = "paper"
    #: Components an environment declares one-hot: ``"plain"`` copies them (the minefield's 18
    #: values) or ``"complement"`` complement-codes them (26 values). Default ``"plain"``.
    #: [simulator]
    one_hot_coding: str = "plain"
    #: What a node's age counts: ``"trials"`` (the paper's "training iterations", §V) or
    #: ``"steps"``. Confidence decays once a trial either way. Default ``"trials"``. [paper]
    age_unit: str = "trials"
    #: Whether a node committed in this LEARN step is reinforced like one that resonated.
    #: Default True [choice: neither source decides; both systems are slower without it].
    reinforce_new_nodes: bool = True
    #: A terminal step: ``"bootstrap"`` runs (2)(3) with max Q(s′, a′) = 1 at a success and 0
    #: at a failure [paper (2)(3), simulator values], or ``"assign"`` sets Q_new = 1 or 0
    #: outright (the simulator's code). Default ``"bootstrap"``.
    terminal_update: str = "bootstrap"
    #: Exploration (Algorithm 2 step 5, "Exploration Strategy [18]", Teng & Tan's
    #: knowledge-based exploration, IAT 2012): ``"knowledge_based"`` draws uniformly among the
    #: valid actions not known to fail (a node of that action with Q below ``initial_q``), all of
    #: them when every one is; ``"uniform"`` among every valid action (the simulator's). Default
    #: ``"knowledge_based"`` [paper; the threshold is our choice].
    exploration: str = "knowledge_based"

    # --- implementation
    #: The search kernel: ``"numba"`` (compiled), ``"numpy"``, or ``"auto"`` (numba when
    #: installed). Both give identical results; only the speed differs. Default ``"auto"``.
    search_kernel: str = "auto"

    # --- any Gymnasium environment. These defaults keep the paper's behaviour; make_agent
    # applies presets.GENERIC_DEFAULTS on environments that are not the paper's.
    #: The rewards' range: ``None`` (used as they are; they must lie in [0, 1]), ``(low,
    #: high)`` (the affine map of ``rules.reward_scaling`` into [0, 1 − γ]), or ``"observed"``
    #: (that map over the rewards seen so far, widened as new ones come). Default None; off the
    #: paper's domains, the range the environment declares, else ``"observed"``. [choice]
    reward_range: tuple[float, float] | str | None = None
    #: The value after a terminal step: ``"outcome"`` (1 at a success, 0 at a failure
    #: [simulator]) or ``"no_further_reward"`` (the mapped value of no further reward, which
    #: keeps the map policy-invariant). Default ``"outcome"``; ``"no_further_reward"`` off the
    #: paper's domains. [choice]
    terminal_values: str = "outcome"
    #: The polarity where the environment gives none: ``"reward_increase"`` (1 on a success or
    #: a reward above the previous step's), ``"td_error"`` (1 where the TD error is positive)
    #: or ``"advantage"`` (``rules.polarity``). Default ``"reward_increase"``; ``"td_error"``
    #: off the paper's domains. [choice]
    polarity_rule: str = "reward_increase"
    #: How LEARN updates the reward field: ``"template"`` (the preset's rule, (1) or (7)) or
    #: ``"assign"`` (the node holds (Q_new, 1 − Q_new)). Default ``"template"``; ``"assign"``
    #: off the paper's domains (with eq. (1) and β³ = 1 a node's Q can only fall). [choice]
    reward_field_update: str = "template"
    #: The TD update: ``"bounded"`` (eq. (2)) or ``"plain"`` (Q + α TD,
    #: ``rules.mapped_q_update``, which stays in [0, 1] under a reward map). Default
    #: ``"bounded"``; ``"plain"`` off the paper's domains. [paper; choice]
    td_update: str = "bounded"
    #: ``"fixed"`` keeps ``initial_q`` as given; ``"zero_return"`` keeps it at the mapped value
    #: of a return of 0 (tabular Q-learning's 0), following an observed map as it widens.
    #: Default ``"fixed"``; ``"zero_return"`` off the paper's domains. [choice]
    initial_q_rule: str = "fixed"
    #: Exploiting: ``"direct_code_access"`` (Algorithm 2) or ``"q_values"`` (the valid action of
    #: highest Q(s, a), an action never learned at s reading ``initial_q``, so optimism
    #: explores). Default ``"direct_code_access"``; ``"q_values"`` off the paper's domains.
    #: [paper; choice]
    action_selection: str = "direct_code_access"
    #: When ``epsilon_decay`` is subtracted: after every ``"trials"`` or every ``"steps"``.
    #: Default ``"trials"``; ``"steps"`` off the paper's domains. [simulator; choice]
    epsilon_schedule: str = "trials"
    #: ``(low, high)`` to scale a ``Box`` observation by instead of its own bounds (for an
    #: unbounded one, such as CartPole's): two sequences of the observation's size, high > low.
    #: Default None. [choice]
    observation_bounds: tuple | None = None
    #: Encodings over which an unbounded ``Box``'s running bounds grow before they are frozen: a
    #: positive integer. Default 1000. [choice]
    running_bounds_steps: int = 1000

    def validate(self) -> None:
        """Check every value; a bad one raises ``ValueError`` naming it and what was expected."""
        choices = {
            "q_estimate": Q_ESTIMATES,
            "reward_vigilance_adaptation": VIGILANCE_ADAPTATIONS,
            "adaptation_signal": ADAPTATION_SIGNALS,
            "template_learning": TEMPLATE_LEARNING,
            "adapted_vigilance_modes": ADAPTED_VIGILANCE_MODES,
            "qpolar_update": QPOLAR_UPDATE_MODES,
            "qpolar_scope": QPOLAR_SCOPES,
            "dca_choice_fields": DCA_CHOICE_FIELDS,
            "confidence_reinforcement": CONFIDENCE_REINFORCEMENT,
            "q_lookup": Q_LOOKUPS,
            "one_hot_coding": ONE_HOT_CODINGS,
            "age_unit": AGE_UNITS,
            "terminal_update": TERMINAL_UPDATES,
            "exploration": EXPLORATIONS,
            "search_kernel": ("auto", "numba", "numpy"),
        }
        for name, allowed in choices.items():
            value = getattr(self, name)
            if value not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {value!r}")
        unit_interval = (
            "state_learning_rate",
            "action_learning_rate",
            "reward_learning_rate",
            "state_vigilance",
            "learn_action_vigilance",
            "perform_action_vigilance",
            "learn_reward_vigilance",
            "perform_reward_vigilance",
            "initial_reward_vigilance",
            "adaptation_rate",
            "td_learning_rate",
            "discount",
            "initial_q",
            "initial_good_q",
            "initial_bad_q",
            "polarity_margin",
            "q_upper_bound",
            "q_lower_bound",
            "initial_epsilon",
            "epsilon_decay",
            "min_epsilon",
            "initial_confidence",
            "confidence_reinforcement_rate",
            "confidence_decay_rate",
            "pruning_confidence_threshold",
            "match_tracking_step",
            "polarization_strength",
            "reward_commit_tolerance",
        )
        numeric = (*unit_interval, "upper_scale", "lower_scale", "certainty_temperature")
        for name in (*numeric, "pruning_age_threshold", "first_step_polarity"):
            setattr(self, name, _plain(getattr(self, name)))
        for name in unit_interval:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{name} must be a number in [0, 1], got {value!r}")
            if not 0.0 <= value <= 1.0:  # exact for any int, however large
                raise ValueError(f"{name} must lie in [0, 1], got {value!r}")
        for name in ("upper_scale", "lower_scale", "certainty_temperature"):
            value = getattr(self, name)
            # Finite, and 1 / value too: T divides Q in (5), the scales multiply Q.
            try:
                ok = not isinstance(value, bool) and isinstance(value, int | float)
                ok = ok and 0 < float(value) < math.inf and math.isfinite(1.0 / float(value))
            except OverflowError:  # an int beyond any float
                ok = False
            if not ok:
                raise ValueError(f"{name} must be a positive finite number, got {value!r}")
        for name in ("choice_parameters", "contributions"):
            try:
                value = tuple(_plain(v) for v in getattr(self, name))
            except TypeError:
                raise ValueError(
                    f"{name} must be 3 numbers in [0, 1], got {getattr(self, name)!r}"
                ) from None
            if len(value) != 3 or not all(
                isinstance(v, int | float) and not isinstance(v, bool) and 0.0 <= v <= 1.0
                for v in value
            ):
                raise ValueError(f"{name} must be 3 numbers in [0, 1], got {value!r}")
            setattr(self, name, tuple(float(v) for v in value))
        if min(self.choice_parameters) <= 0.0:
            raise ValueError(f"choice_parameters must be > 0, got {self.choice_parameters!r}")
        if (
            isinstance(self.pruning_age_threshold, bool)
            or not isinstance(self.pruning_age_threshold, int)
            or self.pruning_age_threshold < 0
        ):
            raise ValueError(
                f"pruning_age_threshold must be a non-negative integer, got "
                f"{self.pruning_age_threshold!r}"
            )
        if type(self.first_step_polarity) is not int or self.first_step_polarity not in (0, 1):
            raise ValueError(
                f"first_step_polarity must be 0 or 1, got {self.first_step_polarity!r}"
            )
        for name in ("pruning", "overwrite_on_perfect_mismatch", "reinforce_new_nodes"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if self.initial_bad_q + self.polarity_margin > self.initial_good_q + 1e-12:
            raise ValueError(
                "QPolar needs initial_bad_q + polarity_margin <= initial_good_q, got "
                f"{self.initial_bad_q} + {self.polarity_margin} > {self.initial_good_q}"
            )
        validate_general_fields(self)

    def q_lookup_vigilances(self) -> tuple[float, float, float]:
        """(ρ^1, ρ^2, ρ^3) of the Q(s, a) lookup under the ``q_lookup`` reading."""
        return {
            "paper": (self.state_vigilance, self.learn_action_vigilance, 0.0),
            "simulator": (0.0, 0.0, 0.0),
            "hybrid": (self.state_vigilance, 0.0, 0.0),
        }[self.q_lookup]

    def to_dict(self) -> dict[str, Any]:
        data = asdict(self)
        for name in ("choice_parameters", "contributions"):
            data[name] = list(data[name])
        if isinstance(self.reward_range, tuple):
            data["reward_range"] = list(self.reward_range)
        if self.observation_bounds is not None:
            data["observation_bounds"] = [
                b if isinstance(b, float) else list(b) for b in self.observation_bounds
            ]
        return data

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> FalconConfig:
        """The config a model file or experiment manifest holds.

        A saved config lists every field its release had. A field it lacks was added later, so
        the file was made under the behaviour before that field existed: it gets
        :data:`RELEASE_0_1_READINGS`' value, not today's default.
        """
        cls.check_names(data)
        values = {**RELEASE_0_1_READINGS, **data}
        for name in ("choice_parameters", "contributions"):
            if name in values:
                values[name] = tuple(values[name])
        return cls(**values)


#: The fields for any Gymnasium environment; at their defaults they keep the paper's behaviour.
GENERAL_FIELDS = (
    "reward_range",
    "terminal_values",
    "polarity_rule",
    "reward_field_update",
    "td_update",
    "initial_q_rule",
    "action_selection",
    "epsilon_schedule",
    "observation_bounds",
    "running_bounds_steps",
)

GENERAL_CHOICES = {
    "terminal_values": ("outcome", "no_further_reward"),
    "polarity_rule": ("reward_increase", "td_error", "advantage"),
    "reward_field_update": ("template", "assign"),
    "epsilon_schedule": ("trials", "steps"),
    "td_update": ("bounded", "plain"),
    "initial_q_rule": ("fixed", "zero_return"),
    "action_selection": ("direct_code_access", "q_values"),
}


def validate_general_fields(config: FalconConfig) -> None:
    """Check the fields for any Gymnasium environment (the block at the end of FalconConfig)."""
    for name, allowed in GENERAL_CHOICES.items():
        if getattr(config, name) not in allowed:
            raise ValueError(f"{name} must be one of {allowed}, got {getattr(config, name)!r}")
    value = config.reward_range
    if value is not None and value != "observed":
        try:
            low, high = (_plain(v) for v in value)
            ok = all(
                isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)
                for v in (low, high)
            )
        except (TypeError, ValueError):
            ok = False
        if not ok or low > high:
            raise ValueError(
                'reward_range must be None, "observed" or (low, high), two finite numbers with '
                f"low <= high, got {value!r}"
            )
        config.reward_range = (float(low), float(high))
        if config.discount >= 1.0:
            raise ValueError("a reward_range needs a discount below 1, got 1")
    if value == "observed" and config.discount >= 1.0:
        raise ValueError("a reward_range needs a discount below 1, got 1")
    bounds = config.observation_bounds
    if bounds is not None:
        try:
            low, high = (_bound_values(part) for part in bounds)
        except (TypeError, ValueError):
            raise ValueError(
                "observation_bounds must be (low, high), two numbers (one bound for every "
                f"component) or two lists of numbers, got {bounds!r}"
            ) from None
        config.observation_bounds = (low, high)
    steps = _plain(config.running_bounds_steps)
    if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
        raise ValueError(f"running_bounds_steps must be a positive integer, got {steps!r}")
    config.running_bounds_steps = steps
