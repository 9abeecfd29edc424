"""Value rules: one pure function per equation of Teng & Tan 2015 that shapes a Q-value.

- :mod:`~flfalcon.rules.bounded_q`        -- Bounded Q-learning, eqs. (2) and (3)
- :mod:`~flfalcon.rules.polarization`     -- Q-value Polarization (QPolar), eq. (4)
- :mod:`~flfalcon.rules.certainty`        -- Certainty-Q, eq. (5)
- :mod:`~flfalcon.rules.reward_vigilance` -- reward vigilance adaptation, eq. (6), BiReward
- :mod:`~flfalcon.rules.polarity`         -- default polarity rules for environments without one
- :mod:`~flfalcon.rules.reward_scaling`   -- rewards of any range and discount mapped for (2)(3)

The agents compose these; they depend on nothing but numpy.
"""

from flfalcon.rules.bounded_q import bootstrap_value, bounded_q_update, temporal_difference_error
from flfalcon.rules.certainty import certainty, certainty_q
from flfalcon.rules.polarity import (
    MissingPolarityWarning,
    advantage_polarity,
    default_polarity,
    td_error_polarity,
)
from flfalcon.rules.polarization import (
    QPOLAR_UPDATE_MODES,
    QPolarState,
    graded_polarization,
    polarized_q,
    qpolar_step,
    update_bad_value,
    update_good_value,
)
from flfalcon.rules.reward_scaling import (
    RewardMap,
    mapped_q_update,
    reward_map,
    scaled_reward,
    terminal_value,
    unscaled_value,
    widened_map,
)
from flfalcon.rules.reward_vigilance import (
    bidirectional_vigilance,
    commit_tolerant_vigilance,
    downward_vigilance,
    upward_vigilance,
)

__all__ = [
    "MissingPolarityWarning",
    "QPOLAR_UPDATE_MODES",
    "QPolarState",
    "RewardMap",
    "advantage_polarity",
    "bidirectional_vigilance",
    "bootstrap_value",
    "bounded_q_update",
    "certainty",
    "certainty_q",
    "commit_tolerant_vigilance",
    "default_polarity",
    "downward_vigilance",
    "graded_polarization",
    "mapped_q_update",
    "polarized_q",
    "qpolar_step",
    "reward_map",
    "scaled_reward",
    "td_error_polarity",
    "temporal_difference_error",
    "terminal_value",
    "unscaled_value",
    "update_bad_value",
    "update_good_value",
    "upward_vigilance",
    "widened_map",
]
