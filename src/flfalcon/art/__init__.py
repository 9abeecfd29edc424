"""Fusion ART (Algorithm 1): the self-organizing network under every FALCON system."""

from flfalcon.art.equations import (
    MATCH_TRACKING_STEP,
    bidirectional_template_learning,
    choice_function,
    decayed_confidence,
    fuzzy_and,
    fuzzy_or,
    match_function,
    norm,
    prunable,
    reinforced_confidence,
    standard_template_learning,
    tracked_state_vigilance,
)
from flfalcon.art.fusion_art import LEARNING_RULES, UNCOMMITTED, FusionART, Resonance

__all__ = [
    "LEARNING_RULES",
    "MATCH_TRACKING_STEP",
    "UNCOMMITTED",
    "FusionART",
    "Resonance",
    "bidirectional_template_learning",
    "choice_function",
    "decayed_confidence",
    "fuzzy_and",
    "fuzzy_or",
    "match_function",
    "norm",
    "prunable",
    "reinforced_confidence",
    "standard_template_learning",
    "tracked_state_vigilance",
]
