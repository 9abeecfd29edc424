"""The hyperparameters of every FALCON system, in one dataclass.

Defaults are Table I of Teng & Tan 2015 and SPEC §2-3; each field's comment gives its symbol and
source. The four switches of SPEC §4 choose the system; a preset is only a name for one
combination of them. Every [choice] the SPEC makes is a field here too, so a user can change it.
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


#: The readings of issue 15 as release 0.1 had them, before each became a parameter. A saved
#: config without one of these fields was made under this value.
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
    """Every parameter of a TD-FALCON / FL-FALCON agent, under a readable name."""

    kind = "FALCON"

    # --- the four switches (SPEC §4)
    q_estimate: str = "bounded"  # "bounded" (2)(3), "qpolar" (4) or "certainty" (5)
    reward_vigilance_adaptation: str = "none"  # "none", "downward" (6) or "bidirectional"
    adaptation_signal: str = "polarized"  # "polarized" (PolarizedQ) or "estimated" (estQ)
    template_learning: str = "standard"  # "standard" (1) or "bidirectional" (7, BiLearn)

    # --- Fusion ART, Table I, per field (state, action, reward)
    choice_parameters: tuple[float, float, float] = (0.1, 0.1, 0.1)  # α^k
    contributions: tuple[float, float, float] = (1 / 3, 1 / 3, 1 / 3)  # γ^k
    state_learning_rate: float = 1.0  # β^1
    action_learning_rate: float = 1.0  # β^2
    reward_learning_rate: float = 1.0  # β^3; BiLearn presets use 0.5 [SPEC choice]
    state_vigilance: float = 0.95  # ρ^1
    learn_action_vigilance: float = 1.0  # ρ^2 in LEARN
    perform_action_vigilance: float = 0.0  # ρ^2 in PERFORM
    match_tracking_step: float = 0.001  # ψ
    overwrite_on_perfect_mismatch: bool = False  # the 2008 simulator's rule [pack], off

    # --- reward vigilance ρ^3
    learn_reward_vigilance: float = 0.5  # fixed ρ^3 in LEARN without adaptation [pack]
    perform_reward_vigilance: float = 0.0  # fixed ρ^3 in PERFORM [pack]
    initial_reward_vigilance: float = 1.0  # adaptive systems start high [SPEC choice]
    # Where the adapted ρ^3 is used [SPEC choice]. §IV-B: ρ^3 "is used to select cognitive nodes
    # that recommend action choices" (PERFORM), and PolarizedQ / estQ time it for LEARN. In LEARN
    # alone it barely acts: Q moves little per step, so a matching node passes any ρ^3 up to ~0.8.
    adapted_vigilance_modes: str = "learn_and_perform"
    adaptation_rate: float = 0.5  # ν
    upper_scale: float = 1.05  # α_u
    lower_scale: float = 0.95  # α_l

    # --- temporal difference learning, Table I
    td_learning_rate: float = 0.1  # α of (2)
    discount: float = 0.5  # γ of (3)
    initial_q: float = 0.5  # the uncommitted node's Q [pack]

    # --- Q-value Polarization (4), Table I
    initial_good_q: float = 0.75  # Q_g
    initial_bad_q: float = 0.25  # Q_b
    polarity_margin: float = 0.5  # Q_m
    q_upper_bound: float = 0.95  # ζ_g (also caps (5))
    q_lower_bound: float = 0.10  # ζ_b
    qpolar_update: str = "both"  # "both" [SPEC: literal reading] or "polarity"

    # --- graded polarization, beyond the paper (docs/classic.md); the defaults are the paper's
    # κ of rules.graded_polarization: Q = Q_new + κ (Q_pol - Q_new); 1 is eq. (4) / (5) exactly.
    polarization_strength: float = 1.0
    # Whose Q_g, Q_b: "agent" (one pair, SPEC's reading) or "state_action" (a pair for each
    # observation and action, kept by the agent; not saved in a model file).
    qpolar_scope: str = "agent"
    # τ of rules.commit_tolerant_vigilance: LEARN's ρ^3 is at most 1 - τ, so a node within τ of
    # Q_new always resonates; 0 is the paper's LEARN.
    reward_commit_tolerance: float = 0.0

    # --- Certainty-Q (5)
    certainty_temperature: float = 0.5  # T

    # --- action selection, ε-greedy with Direct Code Access [pack]
    initial_epsilon: float = 0.5
    epsilon_decay: float = 0.0005  # subtracted after every trial
    min_epsilon: float = 0.005
    dca_choice_fields: str = "all"  # "all" as Algorithm 1 writes it; "state" as the pack does

    # --- confidence and pruning, Table I
    pruning: bool = True
    initial_confidence: float = 0.5  # c_j(0)
    confidence_reinforcement_rate: float = 0.5  # η
    confidence_decay_rate: float = 0.0005  # ζ
    pruning_confidence_threshold: float = 0.65  # c^rec
    pruning_age_threshold: int = 50  # σ^old, trials
    # Which LEARN steps reinforce the resonating node [SPEC choice: polarity 1 only].
    confidence_reinforcement: str = "positive_polarity"

    # --- environments without info["polarity"] (SPEC §2 [choice])
    first_step_polarity: int = 0

    # --- readings the paper leaves open (issue 15; docs/choices.md gives each one's evidence)
    # How Q(s, a) is read: "paper" — vigilance (ρ^1, 1, 0), only a node of action a can
    # resonate, as in LEARN (§IV-A, SPEC §2); "simulator" — (0, 0, 0), the nearest node by
    # choice wins [pack]; "hybrid" — (ρ^1, 0, 0), release 0.1's reading, which can return
    # another action's node at the same state.
    q_lookup: str = "paper"
    # Components an env declares one-hot: "plain" copies them (the pack's 18 minefield values);
    # "complement" complement-codes them like every other component (26 values).
    one_hot_coding: str = "plain"
    # What a node's age σ counts (σ^old = 50 "iterations"): "trials", the unit of the paper's
    # "training iterations" in §V; or "steps", one per learning step. Confidence still decays
    # once a trial either way.
    age_unit: str = "trials"
    # Whether a node committed in this LEARN step is reinforced like a node that resonated.
    reinforce_new_nodes: bool = True
    # A terminal step: "bootstrap" runs (2)(3) with max Q(s', a') = 1 at a success, 0 at a
    # failure [paper (2)(3), pack values]; "assign" sets Q_new = 1 or 0 outright, as the
    # pack's code does.
    terminal_update: str = "bootstrap"
    # Algorithm 2 step 5, "Exploration Strategy [18]": [18] is Teng & Tan's knowledge-based
    # exploration (IAT 2012), which steers exploration away from actions with low Q in similar
    # situations. "knowledge_based": uniform over the valid actions the network does not
    # already know to fail (Q(s, a) read from a node of action a below the initial Q), all of
    # them when every one is known to fail [paper; the threshold is our choice]. "uniform":
    # over every valid action, as the pack does.
    exploration: str = "knowledge_based"

    # --- implementation: "numba" (compiled), "numpy", or "auto" (numba when installed).
    # Both give identical results; this only changes the speed.
    search_kernel: str = "auto"

    # --- any Gymnasium environment (issue 13). These defaults keep the paper's behaviour;
    # make_agent applies presets.GENERIC_DEFAULTS on environments that are not the paper's.
    # None: rewards as they are, in [0, 1]; (low, high): the affine map of
    # rules/reward_scaling.py; "observed": that map over the rewards seen so far.
    reward_range: tuple[float, float] | str | None = None
    terminal_values: str = (
        "outcome"  # "outcome" (1 success, 0 failure) [pack] or "no_further_reward"
    )
    # Without info["polarity"]: SPEC §2's rule, "td_error" or "advantage" (rules.polarity).
    polarity_rule: str = "reward_increase"
    reward_field_update: str = "template"  # "template": the preset's rule; "assign": R = (Q, 1 - Q)
    td_update: str = "bounded"  # "bounded": eq. (2); "plain": Q + α TD (rules.mapped_q_update)
    # "fixed": initial_q as given; "zero_return": initial_q is kept at the mapped value of a
    # return of 0 (rules.terminal_value), and follows an observed map as it widens.
    initial_q_rule: str = "fixed"
    # Exploiting: "direct_code_access" (Algorithm 2) or "q_values": the best Q(s, a) over the
    # valid actions, read by the q_lookup reading; with the paper's, an action no node has
    # learned at s counts initial_q, so an optimistic initial value sends the agent to try it.
    action_selection: str = "direct_code_access"
    epsilon_schedule: str = "trials"  # epsilon_decay is subtracted after every trial or "steps"
    observation_bounds: tuple | None = None  # (low, high) to scale a Box by, instead of its own
    running_bounds_steps: int = 1000  # encodings over which an unbounded Box's bounds grow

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
