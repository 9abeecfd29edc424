"""Default polarity rule for environments that give no ``info["polarity"]``.

Teng & Tan 2015 (Section IV-A) only say the polarity ε(s, a) ∈ {0, 1} comes from "a
polarization function aligned to the reward function". Environments of this package
supply it; for any other environment this rule stands in [choice].
"""

from __future__ import annotations

from flfalcon.art.kernels import jitable

__all__ = [
    "MissingPolarityWarning",
    "advantage_polarity",
    "default_polarity",
    "td_error_polarity",
]


class MissingPolarityWarning(UserWarning):
    """A preset whose rules need a per-step polarity runs on an environment that gives none.

    QPolar (4), Certainty-Q (5) and BiReward read the polarity ε(s, a) of every step. The
    paper's domains give it as ``info["polarity"]``; elsewhere a stand-in rule replaces it
    (:func:`td_error_polarity` or :func:`default_polarity`), and this warning says so, once
    per agent that :func:`~flfalcon.agents.make_agent` builds.
    """


def default_polarity(reward, previous_reward, success, *, first_step_polarity=0):
    """Polarity ε(s, a) of a step, judged from the reward alone.

    ε = 1 if the step reached a success terminal or its reward strictly exceeds the
    previous step's reward; otherwise ε = 0 (no improvement, or a failure).

    Parameters
    ----------
    reward : float
        Reward r of this step.
    previous_reward : float or None
        Reward of the previous step of the same trial; ``None`` on the first step.
    success : bool
        Whether this step reached a success terminal.
    first_step_polarity : {0, 1}, default 0
        Polarity of a first step (``previous_reward is None``) that is not a success.
        There is no earlier reward to improve on, so by default the step is not counted
        as an improvement: 0 unless it succeeds [choice]. Pass 1 to give the first step
        the benefit of the doubt instead.

    Returns
    -------
    int
        ε(s, a): 1 or 0.
    """
    if success:
        return 1
    if previous_reward is None:
        return first_step_polarity
    return 1 if reward > previous_reward else 0


@jitable
def td_error_polarity(td_error):
    """Polarity ε(s, a) of a step, judged by its temporal difference error (3) [choice].

    ε = 1 if TD_err > 0, that is if the step did better than Q(s, a) expected, so that
    bounded Q-learning (2) raises the estimate; otherwise ε = 0.

    This is the general rule for tasks whose reward alone says nothing of progress: under a
    constant reward of -1 a step, "r greater than the previous r" (:func:`default_polarity`)
    gives ε = 0 on every step, and QPolar then sends every Q to Q_b. The TD error instead
    compares the step's outcome, r + γ max Q(s', ·), with what was expected of the action.

    Parameters
    ----------
    td_error : float
        TD_err of the step, eq. (3).

    Returns
    -------
    int
        ε(s, a): 1 or 0.
    """
    return 1 if td_error > 0.0 else 0


@jitable
def advantage_polarity(reward, next_max_q, discount, state_value):
    """Polarity ε(s, a) of a step, judged against the best value known at s [beyond the paper].

    ε = 1 if the step's TD target r + γ max_a' Q(s', a') is at least V(s) = max_a Q(s, a);
    otherwise ε = 0. The TD-error rule (:func:`td_error_polarity`) compares the outcome with
    Q(s, a), the action's own estimate, so a poor action that did better than its low estimate
    counts as good. Here the baseline is the state's running best: an action is good when it
    did as well as the best one known.

    Parameters
    ----------
    reward : float
        The reward r of the step, as eq. (3) uses it (mapped, where a map is in force).
    next_max_q : float
        max_a' Q(s', a') over the valid actions of s', or the terminal value.
    discount : float
        γ of eq. (3).
    state_value : float
        V(s) = max_a Q(s, a), read before the step learns.

    Returns
    -------
    int
        ε(s, a): 1 or 0.
    """
    return 1 if reward + discount * next_max_q >= state_value else 0
