"""The best completion rate any Blue policy can reach on flfalcon/PursuitEvasion-v0.

Red's pursuit is deterministic, so the mission is a finite game that backward induction
solves exactly: V[b, r, c] says whether Blue at cell b, Red at r, after c consecutive steps
inside a safe area, can survive the remaining steps whatever happens. The script prints, for
each mission length, the completion rate of a perfect Blue over the env's random starts (each
start weighted by its probability), the plain share of start pairs it wins, the number of start
pairs, and the seconds it took.

    python docs/experiments/pursuit_optimal.py          # the default mission, 11 steps
    python docs/experiments/pursuit_optimal.py 10,11,12
"""

import sys
import time

import numpy as np

from flfalcon.envs.pursuit_evasion import PursuitEvasionEnv


def solve(N, **kw):
    env = PursuitEvasionEnv(mission_steps=N, **kw)
    env.reset(seed=0)
    S = env.size
    n = S * S
    k = env.max_shelter_steps
    nxt = np.array(env._next_cell).reshape(n, 8)
    area = np.array(env._area_of) >= 0
    redmove = np.empty((n, n), dtype=np.int64)
    for r in range(n):
        if area[r]:
            redmove[r] = r
            continue
        for b in range(n):
            redmove[r, b] = env._red_step(r, b)
    # V[b, r, c] for c in 0..k
    V = np.ones((n, n, k + 1), dtype=bool)
    R = np.arange(n)[None, :]
    for _ in range(N):  # one backward step per remaining mission step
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
        V = newV
    starts = [
        (b, r)
        for b in range(n)
        for r in range(n)
        if not area[b] and not area[r] and env._chebyshev(b, r) >= env.min_start_range
    ]
    # The env draws Blue uniformly, then Red uniformly among the cells far enough from Blue:
    # a start pair's probability is 1 / (blues * reds for that blue).
    reds = {}
    for b, _ in starts:
        reds[b] = reds.get(b, 0) + 1
    weighted = sum(V[b, r, 0] / reds[b] for b, r in starts) / len(reds)
    return {
        "completion (start probability)": round(float(weighted), 4),
        "share of start pairs": round(float(np.mean([V[b, r, 0] for b, r in starts])), 4),
        "start pairs": len(starts),
    }


if __name__ == "__main__":
    for N in [int(v) for v in (sys.argv[1] if len(sys.argv) > 1 else "11").split(",")]:
        t = time.perf_counter()
        print(N, solve(N), round(time.perf_counter() - t, 1), flush=True)
