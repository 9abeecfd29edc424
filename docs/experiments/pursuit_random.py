"""How often the uniformly random valid policy completes a Pursuit-Evasion mission.

This is how the mission length is set (our choice, in the environment's docstring): on the
random policy alone, never on a learner. Run k of R first resets the env with ``seed=k``, and
draws each action uniformly among the valid ones (``info["action_mask"]``) with the generator
``default_rng(1000 + k)``; it runs M missions. The script prints, for each mission length, the
share of missions that end in each outcome and the mean steps a mission.

    python docs/experiments/pursuit_random.py                       # v1, 12 steps, 20 x 500
    python docs/experiments/pursuit_random.py --version v0 --steps 11
    python docs/experiments/pursuit_random.py --steps 10,11,12,13,14 --runs 20 --missions 500
"""

import argparse

import numpy as np

from flfalcon.envs.pursuit_evasion import PursuitEvasionEnv
from flfalcon.envs.pursuit_evasion_v1 import PursuitEvasionV1Env

ENVS = {"v0": PursuitEvasionEnv, "v1": PursuitEvasionV1Env}


def random_outcomes(version, mission_steps, runs, missions):
    """Outcome counts and steps of ``runs`` x ``missions`` random missions."""
    outcomes = {"success": 0, "eliminated": 0, "overstayed": 0}
    steps = 0
    for run in range(runs):
        env = ENVS[version](mission_steps=mission_steps)
        rng = np.random.default_rng(1000 + run)
        _, info = env.reset(seed=run)
        for _ in range(missions):
            while True:
                action = int(rng.choice(np.flatnonzero(info["action_mask"])))
                _, _, terminated, _, info = env.step(action)
                steps += 1
                if terminated:
                    break
            outcomes[info["outcome"]] += 1
            _, info = env.reset()
    return outcomes, steps


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--version", choices=sorted(ENVS), default="v1")
    parser.add_argument("--steps", default="12", help="mission lengths, comma-separated")
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--missions", type=int, default=500)
    args = parser.parse_args()
    for n in [int(v) for v in args.steps.split(",")]:
        outcomes, steps = random_outcomes(args.version, n, args.runs, args.missions)
        total = sum(outcomes.values())
        shares = ", ".join(f"{k} {100 * v / total:.1f} %" for k, v in outcomes.items())
        print(
            f"{args.version}, {n} steps, {args.runs} runs x {args.missions} missions: {shares}; "
            f"{steps / total:.2f} steps a mission",
            flush=True,
        )


if __name__ == "__main__":
    main()
