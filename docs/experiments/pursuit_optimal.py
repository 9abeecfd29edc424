"""The best completion rate any Blue policy can reach on flfalcon/PursuitEvasion-v0 or -v1.

Red's pursuit is deterministic, so the mission is a finite game that backward induction
solves exactly: V[b, r, c] says whether Blue at cell b, Red at r, after c consecutive steps
inside a safe area, can survive the remaining steps whatever happens. The script prints, for
each mission length, the completion rate of a perfect Blue over the env's random starts (each
start weighted by its probability), the plain share of start pairs it wins, the number of start
pairs, and the seconds it took. It then iterates the backup to its fixed point, the states from
which Blue survives a mission of any length, and prints the share of starts among them.

    python docs/experiments/pursuit_optimal.py                  # v0, the default mission, 11
    python docs/experiments/pursuit_optimal.py 10,11,12         # v0, other lengths
    python docs/experiments/pursuit_optimal.py --version v1     # v1, its default mission, 12
"""

import argparse
import time

import numpy as np

from flfalcon.envs.pursuit_evasion import PursuitEvasionEnv
from flfalcon.envs.pursuit_evasion_v1 import PursuitEvasionV1Env

ENVS = {"v0": PursuitEvasionEnv, "v1": PursuitEvasionV1Env}
DEFAULT_STEPS = {"v0": 11, "v1": 12}


def game_tables(env):
    """The env's own rules as arrays: Blue's moves, the safe cells, Red's reply to each Blue."""
    n = env.size * env.size
    nxt = np.array(env._next_cell).reshape(n, 8)
    area = np.array(env._area_of) >= 0
    redmove = np.empty((n, n), dtype=np.int64)
    for r in range(n):
        if area[r]:
            redmove[r] = r
            continue
        for b in range(n):
            redmove[r, b] = env._red_step(r, b)
    return nxt, area, redmove


def backup(V, nxt, area, redmove):
    """One backward step: Blue survives from (b, r, c) if some move survives this step into a
    state that survives the rest."""
    n, k = V.shape[0], V.shape[2] - 1
    R = np.arange(n)[None, :]
    newV = np.zeros_like(V)
    for a in range(8):
        b2 = nxt[:, a]  # (n,)
        valid = b2 >= 0
        b2c = np.where(valid, b2, 0)
        bb = np.broadcast_to(b2c[:, None], (n, n))
        r2 = redmove[R, bb]  # (n,n)
        alive = valid[:, None] & (bb != R) & (r2 != bb)
        ins = area[b2c]
        for c in range(k + 1):
            c2 = np.where(ins, c + 1, 0)  # (n,)
            ok = alive & (c2[:, None] <= k)
            c2c = np.minimum(c2, k)
            val = V[bb, r2, np.broadcast_to(c2c[:, None], (n, n))]
            newV[:, :, c] |= ok & val
    return newV


def start_weights(env, area):
    """The start pairs (b, r) and each one's probability under the env's start rule."""
    if isinstance(env, PursuitEvasionV1Env):  # one legal start drawn uniformly
        size = env.size  # cell = y * size + x
        starts = [(by * size + bx, ry * size + rx) for (bx, by), (rx, ry) in env.legal_starts]
        return starts, np.full(len(starts), 1 / len(starts))
    n = env.size * env.size
    starts = [
        (b, r)
        for b in range(n)
        for r in range(n)
        if not area[b] and not area[r] and env._chebyshev(b, r) >= env.min_start_range
    ]
    # v0 draws Blue uniformly, then Red uniformly among the cells far enough from Blue:
    # a start pair's probability is 1 / (blues * reds for that blue).
    reds = {}
    for b, _ in starts:
        reds[b] = reds.get(b, 0) + 1
    return starts, np.array([1 / (reds[b] * len(reds)) for b, _ in starts])


def rates(V, starts, weights):
    won = np.array([V[b, r, 0] for b, r in starts])
    return {
        "completion (start probability)": round(float(np.sum(weights * won)), 4),
        "share of start pairs": round(float(np.mean(won)), 4),
        "start pairs": len(starts),
    }


def solve(N, version="v0", **kw):
    env = ENVS[version](mission_steps=N, **kw)
    env.reset(seed=0)
    nxt, area, redmove = game_tables(env)
    V = np.ones((len(area), len(area), env.max_shelter_steps + 1), dtype=bool)
    for _ in range(N):  # one backward step per remaining mission step
        V = backup(V, nxt, area, redmove)
    return rates(V, *start_weights(env, area))


def solve_for_ever(version="v0", **kw):
    """The starts from which Blue survives for ever: the backup's greatest fixed point."""
    env = ENVS[version](**kw)
    env.reset(seed=0)
    nxt, area, redmove = game_tables(env)
    V = np.ones((len(area), len(area), env.max_shelter_steps + 1), dtype=bool)
    steps = 0
    while True:  # from all-True the backup only removes states, so this ends
        newV = backup(V, nxt, area, redmove)
        steps += 1
        if np.array_equal(newV, V):
            break
        V = newV
    return {**rates(V, *start_weights(env, area)), "backward steps to the fixed point": steps}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("steps", nargs="?", help="mission lengths, comma-separated")
    parser.add_argument("--version", choices=sorted(ENVS), default="v0")
    args = parser.parse_args()
    lengths = args.steps or str(DEFAULT_STEPS[args.version])
    for N in [int(v) for v in lengths.split(",")]:
        t = time.perf_counter()
        print(N, solve(N, args.version), round(time.perf_counter() - t, 1), flush=True)
    t = time.perf_counter()
    print("any length", solve_for_ever(args.version), round(time.perf_counter() - t, 1))


if __name__ == "__main__":
    main()
