"""Callbacks for :meth:`Agent.learn <flfalcon.agents.base.Agent.learn>`: evaluation, early stop
and logging, as Stable-Baselines3 users know them.

``learn(env, trials=..., callback=...)`` takes one callback, a list of them (run in order), or a
plain function ``f(record)``. Every callback sees every trial's
:class:`~flfalcon.agents.base.TrialRecord`, and training stops at the end of the trial where any
of them returns ``False``.

>>> import gymnasium as gym
>>> import flfalcon
>>> from flfalcon.callbacks import CSVLogger, EvalCallback, StopTrainingOnRewardThreshold
>>> env, eval_env = gym.make("CartPole-v1"), gym.make("CartPole-v1")
>>> agent = flfalcon.make_agent("td-falcon", env)
>>> callbacks = [
...     EvalCallback(eval_env, eval_freq=20, n_eval_episodes=5, best_model_save_path="best"),
...     StopTrainingOnRewardThreshold(475.0, source="eval"),
...     CSVLogger("progress.csv"),
... ]
>>> history = agent.learn(env, trials=200, callback=callbacks)  # doctest: +SKIP

The loggers write these keys, each under the name the field uses (Stable-Baselines3's where it
has one):

============================  ===================================================================
Key                           Value
============================  ===================================================================
``rollout/ep_rew_mean``       mean return of the last ``window`` trials (default 100)
``rollout/ep_len_mean``       mean length of the last ``window`` trials, in steps
``rollout/success_rate``      share of successes among those of known success (NaN if none known)
``trial/episode_return``      the trial's return
``trial/steps``               the trial's length
``trial/success``             1, 0, or NaN (unknown, :func:`~flfalcon.agents.episode_success`)
``falcon/code_population``    the code population after the trial (NaN for a network)
``falcon/epsilon``            the exploration rate ε at the trial's start
``falcon/reward_vigilance``   the reward vigilance ρ³ at the trial's start (NaN: none)
``falcon/exploitation``       the share of the trial's actions that exploited knowledge
``time/fps``                  steps per second since this ``learn`` call began
``time/total_timesteps``      steps so far, over every ``learn`` call with this callback
``time/trials``               trials so far, likewise
``eval/mean_reward``          an :class:`EvalCallback`'s latest mean return (and
                              ``eval/std_reward``, ``eval/mean_ep_length``,
                              ``eval/success_rate``), on the trials it ran
============================  ===================================================================

Put an :class:`EvalCallback` before the loggers in the list, so that they write its results at the
trial it ran.
"""

from __future__ import annotations

import csv
import math
import time
from collections import deque
from pathlib import Path

import numpy as np

from flfalcon.agents.base import TrialRecord, _CallbackGroup, as_callback
from flfalcon.agents.evaluation import evaluate_policy, success_rate

__all__ = [
    "METRIC_KEYS",
    "BaseCallback",
    "CSVLogger",
    "CallbackList",
    "EvalCallback",
    "StopTrainingOnRewardThreshold",
    "TensorBoardLogger",
]

#: The keys every logger writes, in the CSV's column order.
METRIC_KEYS = (
    "time/trials",
    "time/total_timesteps",
    "time/fps",
    "trial/episode_return",
    "trial/steps",
    "trial/success",
    "rollout/ep_rew_mean",
    "rollout/ep_len_mean",
    "rollout/success_rate",
    "falcon/code_population",
    "falcon/epsilon",
    "falcon/reward_vigilance",
    "falcon/exploitation",
    "eval/mean_reward",
    "eval/std_reward",
    "eval/mean_ep_length",
    "eval/success_rate",
)
_EVAL_KEYS = tuple(k for k in METRIC_KEYS if k.startswith("eval/"))


class BaseCallback:
    """The base class of callbacks: override ``_on_trial_end`` (and, if needed,
    ``_on_training_start`` and ``_on_training_end``).

    ``learn`` calls the public methods; they keep the counters below up to date, then call the
    hooks.

    Parameters
    ----------
    verbose : int, default 0
        1 prints what the callback does (an evaluation's result, a stop).

    Attributes
    ----------
    agent : Agent or None
        The agent being trained (set at the training's start).
    env : gymnasium.Env or None
        The training environment.
    num_timesteps : int
        Steps seen, over every ``learn`` call this callback was given to.
    n_trials : int
        Trials seen, likewise.
    metrics : dict
        Values shared by the callbacks of one list (an :class:`EvalCallback` puts its results
        there for the loggers).
    """

    def __init__(self, verbose: int = 0) -> None:
        self.verbose = verbose
        self.agent = None
        self.env = None
        self.num_timesteps = 0
        self.n_trials = 0
        self.metrics: dict = {}
        self.start_time = time.perf_counter()
        self.start_timesteps = 0

    def on_training_start(self, agent, env, metrics: dict | None = None) -> None:
        """Called by ``learn`` before its first trial.

        Parameters
        ----------
        agent : Agent
            The agent being trained.
        env : gymnasium.Env
            The training environment.
        metrics : dict, optional
            The dict shared with the other callbacks of the same list.
        """
        self.agent, self.env = agent, env
        self.metrics = metrics if metrics is not None else {}
        self.start_time = time.perf_counter()
        self.start_timesteps = self.num_timesteps
        self._on_training_start()

    def on_trial_end(self, record: TrialRecord) -> bool:
        """Called by ``learn`` after every trial; ``False`` stops training.

        Parameters
        ----------
        record : TrialRecord
            The trial's record.

        Returns
        -------
        bool
            Whether training goes on.
        """
        self.num_timesteps += int(record.steps)
        self.n_trials += 1
        return self._on_trial_end(record) is not False

    def on_training_end(self) -> None:
        """Called by ``learn`` once training ends (its budget spent, stopped, or failed)."""
        self._on_training_end()

    def _on_training_start(self) -> None:
        """Hook: the training starts."""

    def _on_trial_end(self, record: TrialRecord) -> bool | None:
        """Hook: a trial ended; return ``False`` to stop training."""
        return True

    def _on_training_end(self) -> None:
        """Hook: the training ended."""


class CallbackList(BaseCallback):
    """Several callbacks as one: each sees every trial, in order; any may stop training.

    Parameters
    ----------
    callbacks : list
        :class:`BaseCallback` objects or plain functions ``f(record)``.
    """

    def __init__(self, callbacks: list) -> None:
        super().__init__()
        # learn's own group runs them: one definition of "each sees every trial, in order".
        self._group = _CallbackGroup([as_callback(c) for c in callbacks])
        self.callbacks = self._group.callbacks

    def on_training_start(self, agent, env, metrics: dict | None = None) -> None:
        super().on_training_start(agent, env, metrics)
        self._group.on_training_start(agent, env, self.metrics)

    def _on_trial_end(self, record: TrialRecord) -> bool:
        return self._group.on_trial_end(record)

    def _on_training_end(self) -> None:
        self._group.on_training_end()


class EvalCallback(BaseCallback):
    """Evaluate the greedy policy every ``eval_freq`` trials; keep the best model.

    Each evaluation is :func:`~flfalcon.agents.evaluation.evaluate_policy` on ``eval_env``, with
    the same seeds every time (episode i resets with ``seed + i``), so evaluations compare the
    policies alone. It never trains the agent nor draws from its training generator: training
    with and without it gives the same records.

    Parameters
    ----------
    eval_env : gymnasium.Env
        An environment of its own (not the training env, whose episode it would interrupt).
    eval_freq : int, default 10
        Evaluate after every ``eval_freq`` trials (trials, not steps: FALCON learns by trials).
    n_eval_episodes : int, default 5
        Episodes per evaluation.
    seed : int or None, default 0
        The evaluation episodes' first seed (None: unseeded resets).
    deterministic : bool, default True
        Evaluate the greedy policy (``False``: the exploring one).
    best_model_save_path : str or os.PathLike, optional
        A folder: whenever an evaluation's mean return beats every earlier one, the agent is
        saved there as ``best_model.npz`` (:meth:`Agent.save`).
    log_path : str or os.PathLike, optional
        A folder: the evaluations so far are written there as ``evaluations.npz`` after each
        one, with the arrays ``timesteps``, ``trials``, ``results`` and ``ep_lengths``
        (Stable-Baselines3's names) and ``successes`` (NaN: unknown).
    max_episode_steps : int, optional
        Cap each evaluation episode (as ``evaluate_policy``).
    verbose : int, default 0
        1 prints each evaluation.

    Attributes
    ----------
    evaluations_timesteps, evaluations_trials : list of int
        When each evaluation ran.
    evaluations_results, evaluations_length : list of list
        Each evaluation's per-episode returns and lengths.
    evaluations_successes : list of list
        Each evaluation's per-episode successes (``None``: unknown).
    best_mean_reward, last_mean_reward : float
        The best and the latest mean return (``-inf`` before the first evaluation).
    """

    def __init__(
        self,
        eval_env,
        eval_freq: int = 10,
        n_eval_episodes: int = 5,
        seed: int | None = 0,
        deterministic: bool = True,
        best_model_save_path=None,
        log_path=None,
        max_episode_steps: int | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if isinstance(eval_freq, bool) or not isinstance(eval_freq, int) or eval_freq < 1:
            raise ValueError(f"eval_freq must be a positive integer (trials), got {eval_freq!r}")
        self.eval_env = eval_env
        self.eval_freq = eval_freq
        self.n_eval_episodes = n_eval_episodes
        self.seed = seed
        self.deterministic = deterministic
        self.best_model_save_path = (
            Path(best_model_save_path) if best_model_save_path is not None else None
        )
        self.log_path = Path(log_path) if log_path is not None else None
        self.max_episode_steps = max_episode_steps
        self.evaluations_timesteps: list[int] = []
        self.evaluations_trials: list[int] = []
        self.evaluations_results: list[list[float]] = []
        self.evaluations_length: list[list[int]] = []
        self.evaluations_successes: list[list[bool | None]] = []
        self.best_mean_reward = -math.inf
        self.last_mean_reward = -math.inf

    def _on_training_start(self) -> None:
        if self.eval_env is self.env:
            raise ValueError(
                "EvalCallback needs an eval_env of its own: evaluating on the training env "
                "would reset it in the middle of training"
            )

    def _on_trial_end(self, record: TrialRecord) -> bool:
        if self.n_trials % self.eval_freq == 0:
            self.evaluate()
        return True

    def evaluate(self) -> float:
        """Run one evaluation now, record it, save the model if it is the best; return the
        mean return."""
        returns, lengths, successes = evaluate_policy(
            self.agent,
            self.eval_env,
            n_eval_episodes=self.n_eval_episodes,
            deterministic=self.deterministic,
            seed=self.seed,
            return_episode_rewards=True,
            max_episode_steps=self.max_episode_steps,
        )
        mean = float(np.mean(returns))
        self.last_mean_reward = mean
        self.evaluations_timesteps.append(self.num_timesteps)
        self.evaluations_trials.append(self.n_trials)
        self.evaluations_results.append(returns)
        self.evaluations_length.append(lengths)
        self.evaluations_successes.append(successes)
        self.metrics.update(
            {
                "eval/mean_reward": mean,
                "eval/std_reward": float(np.std(returns)),
                "eval/mean_ep_length": float(np.mean(lengths)),
                "eval/success_rate": success_rate(successes),
                "eval/at_trial": self.n_trials,
            }
        )
        if self.verbose:
            print(
                f"eval at trial {self.n_trials} ({self.num_timesteps} steps): mean return "
                f"{mean:.3f} +/- {np.std(returns):.3f}, length {np.mean(lengths):.1f}"
            )
        if mean > self.best_mean_reward:
            self.best_mean_reward = mean
            if self.best_model_save_path is not None:
                self.best_model_save_path.mkdir(parents=True, exist_ok=True)
                self.agent.save(self.best_model_save_path / "best_model.npz")
                if self.verbose:
                    print(f"new best mean return: saved {self.best_model_save_path}/best_model.npz")
        if self.log_path is not None:
            self._write_log()
        return mean

    def _write_log(self) -> None:
        self.log_path.mkdir(parents=True, exist_ok=True)
        successes = [
            [math.nan if s is None else float(s) for s in e] for e in self.evaluations_successes
        ]
        np.savez(
            self.log_path / "evaluations.npz",
            timesteps=np.array(self.evaluations_timesteps),
            trials=np.array(self.evaluations_trials),
            results=np.array(self.evaluations_results),
            ep_lengths=np.array(self.evaluations_length),
            successes=np.array(successes),
        )


class StopTrainingOnRewardThreshold(BaseCallback):
    """Stop training once the mean return reaches ``reward_threshold``.

    Parameters
    ----------
    reward_threshold : float
        The mean return to reach.
    source : {"training", "eval"}, default "training"
        ``"training"``: the mean return of the last ``window`` training trials (once there are
        ``window`` of them). ``"eval"``: the latest evaluation's mean return, from an
        :class:`EvalCallback` placed before this one in the same list.
    window : int, default 100
        Trials in the training mean.
    verbose : int, default 0
        1 prints the stop.
    """

    def __init__(
        self,
        reward_threshold: float,
        source: str = "training",
        window: int = 100,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if source not in ("training", "eval"):
            raise ValueError(f"source must be 'training' or 'eval', got {source!r}")
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"window must be a positive integer, got {window!r}")
        self.reward_threshold = float(reward_threshold)
        self.source = source
        self.window = window
        self.returns: deque[float] = deque(maxlen=window)

    def _on_trial_end(self, record: TrialRecord) -> bool:
        self.returns.append(float(record.episode_return))
        if self.source == "eval":
            if self.metrics.get("eval/at_trial") != self.n_trials:
                return True  # no evaluation this trial
            mean = self.metrics["eval/mean_reward"]
        elif len(self.returns) < self.window:
            return True
        else:
            mean = float(np.mean(self.returns))
        if mean >= self.reward_threshold:
            if self.verbose:
                print(
                    f"stopping at trial {self.n_trials}: mean return {mean:.3f} reached "
                    f"{self.reward_threshold:g}"
                )
            return False
        return True


class _Logger(BaseCallback):
    """What the loggers share: the metrics of each trial, over a window of recent trials."""

    def __init__(self, window: int = 100, verbose: int = 0) -> None:
        super().__init__(verbose)
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"window must be a positive integer, got {window!r}")
        self.window = window
        self.recent: deque[TrialRecord] = deque(maxlen=window)

    def trial_metrics(self, record: TrialRecord) -> dict[str, float]:
        """The :data:`METRIC_KEYS` values after ``record`` (``eval/*`` only on the trial an
        evaluation ran, NaN otherwise)."""
        self.recent.append(record)
        elapsed = time.perf_counter() - self.start_time
        steps = self.num_timesteps - self.start_timesteps
        values = {
            "time/trials": float(self.n_trials),
            "time/total_timesteps": float(self.num_timesteps),
            "time/fps": steps / elapsed if elapsed > 0 else math.nan,
            "trial/episode_return": float(record.episode_return),
            "trial/steps": float(record.steps),
            "trial/success": math.nan if record.success is None else float(record.success),
            "rollout/ep_rew_mean": float(np.mean([r.episode_return for r in self.recent])),
            "rollout/ep_len_mean": float(np.mean([r.steps for r in self.recent])),
            "rollout/success_rate": success_rate([r.success for r in self.recent]),
            "falcon/code_population": float(record.code_population),
            "falcon/epsilon": float(record.epsilon),
            "falcon/reward_vigilance": float(record.reward_vigilance),
            "falcon/exploitation": float(record.exploitation_rate),
        }
        fresh = self.metrics.get("eval/at_trial") == self.n_trials
        for key in _EVAL_KEYS:
            values[key] = float(self.metrics[key]) if fresh else math.nan
        return values


class CSVLogger(_Logger):
    """Write one row of :data:`METRIC_KEYS` per trial to a CSV file.

    The file is written as training goes (a row flushed per trial), so it can be read while a
    long run trains. An empty cell is a value without meaning or not known (NaN).

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file; its folder is created.
    window : int, default 100
        Trials in the ``rollout/*`` means.
    append : bool, default False
        Add to an existing file (its header is kept) instead of replacing it.
    """

    def __init__(self, path, window: int = 100, append: bool = False) -> None:
        super().__init__(window)
        self.path = Path(path)
        self.append = append
        self._file = None
        self._writer = None

    def _on_training_start(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        exists = self.path.exists() and self.path.stat().st_size > 0
        # A later learn call with this logger goes on with its file, as does append=True.
        mode = "a" if self.n_trials > 0 or (self.append and exists) else "w"
        self._file = self.path.open(mode, newline="", encoding="utf-8")
        self._writer = csv.writer(self._file, lineterminator="\n")
        if mode == "w":
            self._writer.writerow(METRIC_KEYS)

    def _on_trial_end(self, record: TrialRecord) -> bool:
        values = self.trial_metrics(record)
        self._writer.writerow(
            ["" if math.isnan(values[k]) else repr(values[k]) for k in METRIC_KEYS]
        )
        self._file.flush()
        return True

    def _on_training_end(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None


class TensorBoardLogger(_Logger):
    """Write the :data:`METRIC_KEYS` of every trial as TensorBoard scalars.

    Each value is written at step ``time/total_timesteps`` (as Stable-Baselines3 does); NaN
    values are left out. Needs tensorboardX (``pip install "flfalcon[tensorboard]"``, or ``pip
    install tensorboardX``); ``tensorboard --logdir LOG_DIR`` shows the curves.

    Parameters
    ----------
    log_dir : str or os.PathLike
        The folder the event files go to.
    window : int, default 100
        Trials in the ``rollout/*`` means.
    """

    def __init__(self, log_dir, window: int = 100) -> None:
        super().__init__(window)
        try:
            from tensorboardX import SummaryWriter
        except ImportError:
            from flfalcon.install import extra_install_hint

            raise ImportError(
                "TensorBoardLogger needs tensorboardX, which is not installed: "
                f"{extra_install_hint('tensorboard')} (or CSVLogger, which needs nothing)"
            ) from None
        self._summary_writer = SummaryWriter
        self.log_dir = Path(log_dir)
        self.writer = None

    def _on_training_start(self) -> None:
        if self.writer is None:
            self.writer = self._summary_writer(logdir=str(self.log_dir))

    def _on_trial_end(self, record: TrialRecord) -> bool:
        for key, value in self.trial_metrics(record).items():
            if not math.isnan(value):
                self.writer.add_scalar(key, value, global_step=self.num_timesteps)
        return True

    def _on_training_end(self) -> None:
        # Closed at every training's end, so the events are on disk; a later learn call with
        # this logger adds a new event file to the folder, which TensorBoard reads as one run.
        if self.writer is not None:
            self.writer.close()
            self.writer = None
