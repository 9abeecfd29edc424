"""The learning agents: TD-FALCON, FL-FALCON and the baselines, each reachable by preset name."""

from flfalcon.agents.base import TRIAL_FIELDS, Agent, TrainingHistory, TrialRecord
from flfalcon.agents.baselines import QLearningAgent, QLearningConfig, RandomAgent
from flfalcon.agents.config import FalconConfig
from flfalcon.agents.encoding import ObservationEncoder
from flfalcon.agents.evaluation import evaluate_policy
from flfalcon.agents.falcon import FalconAgent, Rule
from flfalcon.agents.persistence import ModelFileError, load_agent, save_agent
from flfalcon.agents.presets import (
    PRESET_TABLE,
    PRESETS,
    SB3_PRESETS,
    env_reports_polarity,
    make_agent,
    needs_polarity,
    paper_name,
    preset_config,
    preset_switches,
)
from flfalcon.agents.success import episode_success

__all__ = [
    "PRESETS",
    "PRESET_TABLE",
    "SB3_PRESETS",
    "TRIAL_FIELDS",
    "Agent",
    "FalconAgent",
    "FalconConfig",
    "ModelFileError",
    "ObservationEncoder",
    "QLearningAgent",
    "QLearningConfig",
    "RandomAgent",
    "Rule",
    "TrainingHistory",
    "TrialRecord",
    "env_reports_polarity",
    "episode_success",
    "evaluate_policy",
    "load_agent",
    "make_agent",
    "needs_polarity",
    "paper_name",
    "preset_config",
    "preset_switches",
    "save_agent",
]
