"""Every system of the paper's figures as a named preset.

A FALCON preset is only a name for one combination of :class:`FalconConfig`'s four switches (and
BiLearn's reward learning rate); ``make_agent`` applies a user's overrides on top.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym

from flfalcon.agents.base import Agent, check_single_env
from flfalcon.agents.baselines import QLearningAgent, QLearningConfig, RandomAgent
from flfalcon.agents.config import FalconConfig
from flfalcon.agents.falcon import FalconAgent
from flfalcon.agents.rewards import find_reward_range

# BiLearn with β^3 = 1 would be eq. (1) again, so BiLearn systems learn the reward field at
# half rate [choice; the reproduction report sweeps it].
_BILEARN = {"template_learning": "bidirectional", "reward_learning_rate": 0.5}


@dataclass(frozen=True)
class Preset:
    name: str
    paper_name: str
    kind: str  # "falcon", "q-learning" or "monte-carlo"
    switches: dict[str, Any] = field(default_factory=dict)
    description: str = ""


_PRESET_LIST = (
    Preset(
        "td-falcon",
        "TD-FALCON",
        "falcon",
        {
            "q_estimate": "bounded",
            "reward_vigilance_adaptation": "none",
            "template_learning": "standard",
        },
        "bounded Q-learning (2)(3), fixed reward vigilance, template learning (1)",
    ),
    Preset(
        "td-falcon-rva",
        "TD-FALCON-Reward-Vigilance-Adaptation",
        "falcon",
        {
            "q_estimate": "bounded",
            "reward_vigilance_adaptation": "downward",
            "adaptation_signal": "estimated",
            "template_learning": "standard",
        },
        "bounded Q, downward reward vigilance adaptation (6) from the learned Q",
    ),
    Preset(
        "fl-falcon-polarizedq",
        "FL-FALCON-PolarizedQ",
        "falcon",
        {
            "q_estimate": "qpolar",
            "reward_vigilance_adaptation": "bidirectional",
            "adaptation_signal": "polarized",
            **_BILEARN,
        },
        "QPolar (4), BiReward from the polarized Q, BiLearn (7)",
    ),
    Preset(
        "fl-falcon-estq",
        "FL-FALCON-estQ",
        "falcon",
        {
            "q_estimate": "qpolar",
            "reward_vigilance_adaptation": "bidirectional",
            "adaptation_signal": "estimated",
            **_BILEARN,
        },
        "QPolar (4), BiReward from the learned Q, BiLearn (7)",
    ),
    Preset(
        "fl-falcon-certaintyq",
        "FL-FALCON-CertaintyQ",
        "falcon",
        {
            "q_estimate": "certainty",
            "reward_vigilance_adaptation": "bidirectional",
            "adaptation_signal": "polarized",
            **_BILEARN,
        },
        "Certainty-Q (5), BiReward from the certainty-raised Q, BiLearn (7)",
    ),
    Preset(
        "td-falcon-qpolar-estq-bilearn",
        "TD-FALCON-QPolar-estQ-BiLearn",
        "falcon",
        {
            "q_estimate": "qpolar",
            "reward_vigilance_adaptation": "downward",
            "adaptation_signal": "estimated",
            **_BILEARN,
        },
        "QPolar (4), downward adaptation (6) from the learned Q, BiLearn (7)",
    ),
    Preset(
        "td-falcon-qpolar-estq-bireward",
        "TD-FALCON-QPolar-estQ-BiReward",
        "falcon",
        {
            "q_estimate": "qpolar",
            "reward_vigilance_adaptation": "bidirectional",
            "adaptation_signal": "estimated",
            "template_learning": "standard",
        },
        "QPolar (4), BiReward from the learned Q, template learning (1)",
    ),
    Preset(
        "q-learning",
        "Q-learning",
        "q-learning",
        {},
        (
            "tabular Q-learning on the exact observation, TD-FALCON's ε schedule, γ and "
            "initial Q, its own α = 0.5 (the simulator's QAlpha), uniform exploration"
        ),
    ),
    Preset(
        "monte-carlo",
        "Monte-Carlo-Simulation",
        "monte-carlo",
        {},
        "uniformly random valid actions; no learning",
    ),
)

#: What a FALCON preset uses on an environment that is not one of the paper's (docs/choices.md,
#: "Any Gymnasium environment"; each measured against its alternative,
#: docs/figures/classic_ablations.md). On the paper's Minefield and Pursuit-Evasion the presets
#: keep Table I's values.
GENERIC_DEFAULTS: dict[str, Any] = {
    "discount": 0.9,
    "td_learning_rate": 0.5,  # α: the Q-learning baseline's (the simulator's QAlpha)
    "initial_q_rule": "zero_return",  # Q-learning's 0, mapped
    "terminal_values": "no_further_reward",
    "polarity_rule": "td_error",
    "reward_field_update": "assign",
    "td_update": "plain",
    "epsilon_schedule": "steps",
    "epsilon_decay": 2.5e-5,  # per step: 0.5 to 0.005 in about 20,000 steps
    "action_selection": "q_values",  # untried actions read initial_q: optimism explores
    "pruning": False,  # a pruned (s, a) reads the optimistic initial_q again
}


#: What the Q-learning baseline uses on an environment that is not one of the paper's: the
#: discount and ε schedule of :data:`GENERIC_DEFAULTS`, and the textbook terminal value and
#: initial Q, 0 (no further reward; the raw units of the same values FALCON maps). The paper's
#: rule, like for like with FALCON; its learning rate stays its own (QAlpha, 0.5).
GENERIC_Q_LEARNING_DEFAULTS: dict[str, Any] = {
    "discount": GENERIC_DEFAULTS["discount"],
    "epsilon_schedule": GENERIC_DEFAULTS["epsilon_schedule"],
    "epsilon_decay": GENERIC_DEFAULTS["epsilon_decay"],
    "initial_q": 0.0,
    "success_terminal_value": 0.0,
    "failure_terminal_value": 0.0,
}


def is_paper_domain(env: gym.Env) -> bool:
    """Whether ``env`` is one of the paper's domains: its unwrapped env says ``paper_domain``."""
    return bool(getattr(env.unwrapped, "paper_domain", False))


def generic_defaults(env: gym.Env, kind: str = "falcon") -> dict[str, Any]:
    """The parameters :func:`make_agent` sets for a preset of ``kind`` on ``env``.

    None on the paper's domains. Elsewhere, for FALCON, :data:`GENERIC_DEFAULTS` and the reward
    range the environment declares (:func:`~flfalcon.agents.rewards.find_reward_range`), or
    ``"observed"`` when it declares none; for Q-learning :data:`GENERIC_Q_LEARNING_DEFAULTS`.
    """
    if is_paper_domain(env):
        return {}
    if kind == "q-learning":
        return dict(GENERIC_Q_LEARNING_DEFAULTS)
    found = find_reward_range(env)
    return {**GENERIC_DEFAULTS, "reward_range": found if found is not None else "observed"}


#: What the classic suite (docs/classic.md, docs/figures/classic/classic_summary.csv: 10 runs,
#: final return with 95 % bootstrap intervals) measured for a preset that needs a polarity, with
#: the polarity from the TD error's sign, as :data:`GENERIC_DEFAULTS` set it. The guard quotes it.
_CLASSIC_SUITE_WITHOUT_POLARITY = {
    "fl-falcon-polarizedq": (
        "FL-FALCON-PolarizedQ beat random play outside the intervals on 2 of 9 environments; "
        "Taxi-v4 -199.16 against random's -186.73 and td-falcon's 7.83, "
        "CliffWalking-v1 -221.62 against td-falcon's -60.74"
    ),
    "fl-falcon-estq": (
        "FL-FALCON-estQ beat random play outside the intervals on 1 of 9 environments; "
        "Taxi-v4 -191.97 against random's -186.73 and td-falcon's 7.83, "
        "CliffWalking-v1 -217.04 against td-falcon's -60.74"
    ),
}
_CLASSIC_SUITE_OTHERS = (
    "the suite did not run this preset; FL-FALCON-PolarizedQ, which it ran, beat random play "
    "outside the intervals on 2 of 9 environments (Taxi-v4 -199.16 against random's -186.73 "
    "and td-falcon's 7.83)"
)

_POLARITY_RULE_TEXT = {
    "td_error": "the sign of the TD error (polarity_rule='td_error': 1 where TD_err > 0)",
    "reward_increase": (
        "the reward's rise (polarity_rule='reward_increase': 1 where the reward exceeds the "
        "previous step's or the step succeeds)"
    ),
    "advantage": (
        "the step's TD target against the state's best value (polarity_rule='advantage': 1 "
        "where r + γ max Q(s', ·) >= max Q(s, ·))"
    ),
}


def config_needs_polarity(config: FalconConfig) -> bool:
    """Whether a FALCON configuration reads a per-step polarity ε(s, a) to shape its values.

    QPolar (4) and Certainty-Q (5) choose the learned Q by it, and BiReward the direction ρ^3
    moves in. (Confidence reinforcement reads it too, in every system; it only decides which
    nodes survive pruning, so it is not counted here.)
    """
    return (
        config.q_estimate in ("qpolar", "certainty")
        or config.reward_vigilance_adaptation == "bidirectional"
    )


def needs_polarity(name: str) -> bool:
    """Whether the preset ``name`` needs a polarity signal: ``info["polarity"]`` from the env, or
    :class:`~flfalcon.envs.polarity.PolarityFromProgress` around it (see docs/choices.md)."""
    preset = get_preset(name)
    return preset.kind == "falcon" and config_needs_polarity(FalconConfig(**preset.switches))


def env_reports_polarity(env: gym.Env) -> bool:
    """Whether ``env`` says it gives ``info["polarity"]`` on every step.

    True for the paper's domains (:func:`is_paper_domain`) and for an env of which some layer,
    a wrapper or the env itself, has the class attribute ``reports_polarity = True``, as
    :class:`~flfalcon.envs.polarity.PolarityFromProgress` has. An env that gives the key without
    saying so is found out on its first step instead (see :func:`make_agent`).
    """
    if is_paper_domain(env):
        return True
    layer = env
    for _ in range(1000):  # a wrapper chain is short; a cycle must not hang
        if getattr(type(layer), "reports_polarity", False) is True:
            return True
        inner = getattr(layer, "env", None) if isinstance(layer, gym.Wrapper) else None
        if inner is None:
            break
        layer = inner
    return getattr(type(env.unwrapped), "reports_polarity", False) is True


def missing_polarity_message(name: str, config: FalconConfig) -> str:
    """The text of the :class:`~flfalcon.rules.polarity.MissingPolarityWarning` for preset
    ``name`` built with ``config``."""
    uses = []
    if config.q_estimate == "qpolar":
        uses.append("QPolar (4)")
    elif config.q_estimate == "certainty":
        uses.append("Certainty-Q (5)")
    if config.reward_vigilance_adaptation == "bidirectional":
        uses.append("BiReward")
    measured = _CLASSIC_SUITE_WITHOUT_POLARITY.get(name, _CLASSIC_SUITE_OTHERS)
    if config.polarity_rule != "td_error":
        measured = f"with the TD-error rule instead, {measured}"
    return (
        f"{name} uses {' and '.join(uses)}, which need a per-step polarity, and this env gave "
        f"no info['polarity']: the polarity comes from {_POLARITY_RULE_TEXT[config.polarity_rule]}"
        f" instead. On Gymnasium's classic suite (docs/classic.md) {measured}. Use 'td-falcon' "
        "here, or give a polarity: wrap the env in "
        "flfalcon.envs.PolarityFromProgress(env, potential) (docs/choices.md)"
    )


PRESET_TABLE = {p.name: p for p in _PRESET_LIST}
PRESETS = tuple(PRESET_TABLE)

#: Stable-Baselines3 learners, built by :mod:`flfalcon.agents.sb3_adapter` (the ``sb3`` extra).
#: Apart from ``PRESETS``, which every core install can build; overrides are SB3's keyword
#: arguments (see the adapter).
_SB3_PRESET_LIST = (
    Preset("sb3-dqn", "DQN (SB3)", "sb3", {"algorithm": "stable_baselines3.DQN"}, "deep Q-network"),
    Preset(
        "sb3-qrdqn",
        "QR-DQN (SB3)",
        "sb3",
        {"algorithm": "sb3_contrib.QRDQN"},
        "quantile-regression deep Q-network",
    ),
    Preset("sb3-ppo", "PPO (SB3)", "sb3", {"algorithm": "stable_baselines3.PPO"}, "PPO"),
    Preset(
        "sb3-maskable-ppo",
        "MaskablePPO (SB3)",
        "sb3",
        {"algorithm": "sb3_contrib.MaskablePPO"},
        "PPO that never samples an action info['action_mask'] rules out",
    ),
)
SB3_PRESET_TABLE = {p.name: p for p in _SB3_PRESET_LIST}
SB3_PRESETS = tuple(SB3_PRESET_TABLE)


def get_preset(name: str) -> Preset:
    if isinstance(name, str) and name in SB3_PRESET_TABLE:
        return SB3_PRESET_TABLE[name]
    if not isinstance(name, str) or name not in PRESET_TABLE:
        raise ValueError(
            f"unknown preset {name!r}; expected one of {', '.join(PRESETS + SB3_PRESETS)}"
        )
    return PRESET_TABLE[name]


def preset_switches(name: str) -> dict[str, Any]:
    """The parameters a preset sets, on top of the Table I defaults."""
    return dict(get_preset(name).switches)


def paper_name(name: str) -> str:
    """The system's name in the paper's figures, e.g. ``FL-FALCON-PolarizedQ``."""
    return get_preset(name).paper_name


def preset_config(name: str, **overrides) -> FalconConfig | QLearningConfig | None:
    """The configuration a preset gives, with ``overrides`` applied by parameter name."""
    preset = get_preset(name)
    if preset.kind == "sb3":
        raise ValueError(
            f"preset {name!r} is a Stable-Baselines3 learner; its hyperparameters are SB3's "
            "(flfalcon.agents.sb3_adapter), not a flfalcon configuration"
        )
    if preset.kind == "monte-carlo":
        if overrides:
            raise ValueError(f"preset 'monte-carlo' takes no parameters, got {sorted(overrides)}")
        return None
    config_class = FalconConfig if preset.kind == "falcon" else QLearningConfig
    unknown = sorted(set(overrides) - set(config_class.parameter_names()))
    if unknown:
        raise ValueError(
            f"unknown parameter(s) {unknown} for preset {name!r}; expected any of "
            f"{', '.join(config_class.parameter_names())}"
        )
    return config_class(**{**preset.switches, **overrides})


def make_agent(name: str, env: gym.Env, seed: int = 0, tuned: bool = False, **overrides) -> Agent:
    """Build the preset ``name`` for ``env``: ``make_agent("fl-falcon-polarizedq", env)``.

    ``overrides`` set any parameter of the preset by its readable name, e.g.
    ``make_agent("td-falcon", env, state_vigilance=0.9)``; for an ``sb3-*`` preset they are
    Stable-Baselines3's hyperparameters (:mod:`flfalcon.agents.sb3_adapter`). A FALCON or
    Q-learning preset on an environment that is not one of the paper's starts from
    :func:`generic_defaults` instead of Table I's values where they differ; overrides win over
    both.

    A preset that needs a polarity (:func:`config_needs_polarity`: QPolar, Certainty-Q or
    BiReward) on an env that does not say it gives one (:func:`env_reports_polarity`) warns
    once, with a :class:`~flfalcon.rules.polarity.MissingPolarityWarning`: at the agent's first
    learning step whose ``info`` has no ``"polarity"``. The warning waits for that step because
    only stepping shows whether an env gives the key; an env that gives it on every step never
    warns, declared or not.

    ``tuned=True`` starts from the shipped tuned settings of ``name`` on ``env``'s id
    (``flfalcon/experiments/presets/tuned/<env>/<name>.toml``, or the variant tuned with the
    env's kwargs: :mod:`flfalcon.agents.tuned`), says in one line on stderr where they came
    from, and raises ``ValueError`` for an env id or env kwargs with none; overrides still
    win. Without it, the paper's domains keep Table I's values.
    """
    check_single_env(env)
    preset = get_preset(name)
    source = None
    if tuned:
        import sys

        from flfalcon.agents.tuned import tuned_settings

        spec = getattr(env, "spec", None)
        source = tuned_settings(
            name, None if spec is None else spec.id, None if spec is None else spec.kwargs
        )
        overrides = {**source.overrides, **overrides}
        print(source.describe(), file=sys.stderr)
    if preset.kind == "sb3":  # imported here only: the core install has no torch
        from flfalcon.agents.sb3_adapter import make_sb3_agent

        agent = make_sb3_agent(name, env, seed=seed, **overrides)
    else:
        if preset.kind in ("falcon", "q-learning"):
            overrides = {**generic_defaults(env, preset.kind), **overrides}
        config = preset_config(name, **overrides)
        classes = {"falcon": FalconAgent, "q-learning": QLearningAgent, "monte-carlo": RandomAgent}
        agent = classes[preset.kind].for_env(env, config, seed=seed)
        if (
            preset.kind == "falcon"
            and config_needs_polarity(config)
            and not env_reports_polarity(env)
        ):
            agent.warn_without_polarity(missing_polarity_message(name, config))
    agent.preset = name
    if source is not None:
        agent.tuned_from = str(source.path)
    spec = getattr(env, "spec", None)
    if spec is not None:
        kwargs = {k: v for k, v in spec.kwargs.items() if k != "render_mode"}
        agent.env_spec = {"id": spec.id, "kwargs": kwargs}
        if spec.max_episode_steps is not None:  # gymnasium's time limit, not an env argument
            agent.env_spec["max_episode_steps"] = int(spec.max_episode_steps)
    return agent
