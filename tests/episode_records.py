"""Episode records shared by the environment tests: a seeded random valid policy, and their
comparison (observations and action masks as arrays, every other info value exactly)."""

from __future__ import annotations

import numpy as np


def run_trials(env, n_trials, seed, policy_seed):
    """Record every (obs, reward, terminated, truncated, info) of a seeded random valid policy."""
    rng = np.random.default_rng(policy_seed)
    record = []
    obs, info = env.reset(seed=seed)
    for _ in range(n_trials):
        record.append((obs, info))
        while True:
            action = int(rng.choice(np.flatnonzero(info["action_mask"])))
            obs, reward, terminated, truncated, info = env.step(action)
            record.append((obs, reward, terminated, truncated, info))
            if terminated or truncated:
                break
        obs, info = env.reset()
    return record


def same_record(a, b) -> bool:
    if len(a) != len(b):
        return False
    for ra, rb in zip(a, b, strict=True):
        for xa, xb in zip(ra, rb, strict=True):
            if isinstance(xa, dict):
                if xa.keys() != xb.keys() or any(
                    not np.array_equal(xa[k], xb[k]) if k == "action_mask" else xa[k] != xb[k]
                    for k in xa
                ):
                    return False
            elif not np.array_equal(xa, xb):
                return False
    return True
